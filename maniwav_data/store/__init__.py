"""The store layer: the workspace and everything kept in it, local or in object storage.

Modules: :mod:`.workspace` (the opened workspace: manifest, recordings, their arrays, and
the readers of what later stages wrote: episodes, poses, calibration, augmented audio),
:mod:`.episodes` (``episodes.parquet`` and ``episode_poses.parquet``),
:mod:`.augmented` (what ``maniwav augment`` wrote, read back), :mod:`.offset`
(the calibrated latency), :mod:`.location` (a workspace root as a local path or URL),
:mod:`.remote` and :mod:`.source_cache` (object storage and cached remote sources),
:mod:`.listing` (listing input folders), :mod:`.atomic` (atomic writes),
:mod:`.checked` (checksummed arrays), :mod:`.schema` (JSON Schema validation) and
:mod:`.writer_lock` (one writer per stage).

It imports :mod:`maniwav_data.media` and :mod:`maniwav_data.errors`, never a stage.
"""
