"""The media layer: reading what a GoPro MP4 holds, below every stage.

Modules: :mod:`.mp4box` (bounded ISO-BMFF box reading), :mod:`.probe` (streams, timecode,
chapters, edit lists), :mod:`.gpmf` (GoPro telemetry), :mod:`.timebase` (exact frame and
sample times), :mod:`.audio` (lossless audio extraction at the native rate),
:mod:`.chapters` (a recording's video as chapter files, the layout :mod:`.frames` reads by),
:mod:`.frames` (decoding frame ranges, cropped and scaled in FFmpeg's filter graph) and
:mod:`.features` (audio features: log-mel and ManiWAV's AST fbank), and
:mod:`.allocator` (keeping decoding's large blocks out of glibc's heaps).

This layer imports only :mod:`maniwav_data.errors`: it knows files and streams, not
workspaces (:mod:`maniwav_data.store`) or stages. Import from the modules; the package
itself imports nothing, so importing one reader stays cheap.
"""
