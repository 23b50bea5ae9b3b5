"""``--by csv``: episode boundaries given by the user, as times or frames per recording.

The CSV has a header and one row per episode::

    recording,start_s,end_s[,task]        times on the recording's video clock, end exclusive
    recording,start_frame,stop_frame[,task]   frame indices, stop exclusive

``recording`` is a recording id of the workspace, or the file name (or stem) of its first
chapter. A row may use either pair of columns; empty cells fall back to the other pair.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import pandas as pd

from ..errors import ConfigError, InputError
from ..remote import is_file, is_url, read_bytes, source_name
from ..workspace import Recording, Workspace
from .common import Candidate, Dropped, Proposal, frames_for_times

_TIME = ("start_s", "end_s")
_FRAME = ("start_frame", "stop_frame")


def _lookup(recordings: list[Recording]) -> dict[str, str]:
    names: dict[str, str] = {}
    for r in recordings:
        names[r.recording_id] = r.recording_id
        if r.sources:
            name = source_name(r.sources[0])  # a local path's or a URL's file name
            names.setdefault(name, r.recording_id)
            names.setdefault(Path(name).stem, r.recording_id)
    return names


def _cell(row: pd.Series, col: str) -> float | None:
    if col not in row or row[col] is None:
        return None
    try:
        value = float(row[col])
    except (TypeError, ValueError):
        return None
    return None if math.isnan(value) else value


def propose(ws: Workspace, recordings: list[Recording], csv_path: str | Path) -> Proposal:
    """Candidates from ``csv_path``.

    Raises:
        InputError: when the file is missing or not CSV.
        ConfigError: when it lacks the columns, names an unknown recording, or has a row
            with neither times nor frames.
    """
    path = csv_path if isinstance(csv_path, str) and is_url(csv_path) else Path(csv_path)
    if not is_file(path):
        raise InputError("no such CSV file", path)
    try:
        df = pd.read_csv(io.BytesIO(read_bytes(path)), dtype={"recording": str, "task": str})
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        raise InputError(f"not a readable CSV ({err})", path) from err
    df.columns = [str(c).strip() for c in df.columns]
    if "recording" not in df.columns:
        raise ConfigError(f"{path}: needs a 'recording' column (found {', '.join(df.columns)})")
    if not (set(_TIME) <= set(df.columns) or set(_FRAME) <= set(df.columns)):
        raise ConfigError(
            f"{path}: needs columns start_s,end_s or start_frame,stop_frame "
            f"(found {', '.join(df.columns)})"
        )
    names = _lookup(recordings)
    out = Proposal()
    times_cache: dict[str, object] = {}
    for i, row in df.iterrows():
        line = int(str(i)) + 2  # 1-based, after the header
        key = str(row["recording"]).strip()
        if key not in names:
            raise ConfigError(
                f"{path} line {line}: no recording {key!r} in the workspace (use a recording id "
                "or the file name of its first chapter)"
            )
        rec_id = names[key]
        task = "" if "task" not in df.columns or pd.isna(row["task"]) else str(row["task"])
        f0, f1 = _cell(row, "start_frame"), _cell(row, "stop_frame")
        t0, t1 = _cell(row, "start_s"), _cell(row, "end_s")
        if f0 is not None and f1 is not None:
            if f0 != int(f0) or f1 != int(f1):
                raise ConfigError(f"{path} line {line}: frame numbers must be whole numbers")
            start, stop = int(f0), int(f1)
        elif t0 is not None and t1 is not None:
            if rec_id not in times_cache:
                times_cache[rec_id] = ws.frame_times_s(rec_id)
            start, stop = frames_for_times(times_cache[rec_id], t0, t1)  # type: ignore[arg-type]
            if t1 <= t0:
                out.dropped.append(
                    Dropped(rec_id, t0, t1, f"csv line {line}: end is not after start")
                )
                continue
        else:
            raise ConfigError(f"{path} line {line}: give start_s,end_s or start_frame,stop_frame")
        out.candidates.append(Candidate(rec_id, start, stop, task=task, label=f"csv line {line}"))
    return out
