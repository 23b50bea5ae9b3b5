"""``--by csv``: episode boundaries given by the user, as times or frames per recording.

The CSV has a header and one row per episode::

    recording,start_s,end_s[,task]        times on the recording's video clock, end exclusive
    recording,start_frame,stop_frame[,task]   frame indices, stop exclusive

``recording`` is a recording id of the workspace, or the file name (or stem) of its first
chapter. A row may use either pair of columns; empty cells fall back to the other pair.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

from maniwav_data.errors import ConfigError, InputError
from maniwav_data.store.location import Location
from maniwav_data.store.workspace import Recording, Workspace

from .common import Candidate, Dropped, Proposal, frames_for_times

_TIME = ("start_s", "end_s")
_FRAME = ("start_frame", "stop_frame")
_EXTRA = "\0extra"  # where DictReader puts cells past the header's columns


def _lookup(recordings: list[Recording]) -> dict[str, str]:
    names: dict[str, str] = {}
    for r in recordings:
        names[r.recording_id] = r.recording_id
        if r.sources:
            name = r.locations[0].name  # a local path's or a URL's file name
            names.setdefault(name, r.recording_id)
            names.setdefault(Path(name).stem, r.recording_id)
    return names


def _cell(row: dict[str, Any], col: str, where: str) -> float | None:
    """The number in ``col``; None when the cell is empty or the column absent."""
    text = row.get(col)
    if text is None or not str(text).strip():
        return None
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{where}: {col} {str(text).strip()!r} is not a number") from None
    if not math.isfinite(value):  # "inf", "nan", or 1e400 (which float() makes inf)
        raise ConfigError(f"{where}: {col} {str(text).strip()!r} is not a finite number")
    return value


def propose(ws: Workspace, recordings: list[Recording], csv_path: str | Path) -> Proposal:
    """Candidates from ``csv_path``.

    Raises:
        InputError: when the file is missing or not CSV.
        ConfigError: when it lacks the columns, names an unknown recording, or has a row
            with neither times nor frames.
    """
    table = Location.of(csv_path)
    path = table.path if table.remote else Path(str(csv_path))  # as given, in messages
    if not table.is_file():
        raise InputError("no such CSV file", path)
    # a streaming read of text cells: numbers are parsed per cell below, so that an error
    # names its line and column (pandas' guesses turned 200k rows into minutes, an empty
    # cell into 'nan' and a trailing comma into an index column)
    try:
        text = io.TextIOWrapper(io.BytesIO(table.read_bytes()), encoding="utf-8-sig", newline="")
        reader = csv.DictReader(text, restkey=_EXTRA)
        header = [str(c).strip() for c in reader.fieldnames or []]
    except (UnicodeDecodeError, csv.Error) as err:
        raise InputError(f"not a readable CSV ({err})", path) from err
    if not header:
        raise InputError("not a readable CSV (no header line)", path)
    reader.fieldnames = header
    if "recording" not in header:
        raise ConfigError(f"{path}: needs a 'recording' column (found {', '.join(header)})")
    if not (set(_TIME) <= set(header) or set(_FRAME) <= set(header)):
        raise ConfigError(
            f"{path}: needs columns start_s,end_s or start_frame,stop_frame "
            f"(found {', '.join(header)})"
        )
    names = _lookup(recordings)
    out = Proposal()
    times_cache: dict[str, object] = {}
    rows = iter(reader)
    while True:
        try:
            row = next(rows)
        except StopIteration:
            break
        except (UnicodeDecodeError, csv.Error) as err:
            raise InputError(f"not a readable CSV ({err})", path) from err
        line = reader.line_num
        where = f"{path} line {line}"
        if any(str(v).strip() for v in row.get(_EXTRA) or ()):  # a trailing comma is fine
            raise ConfigError(f"{where}: more cells than the header's {len(header)} columns")
        key = str(row["recording"] or "").strip()
        if not key:
            raise ConfigError(f"{where}: the recording cell is empty")
        if key not in names:
            raise ConfigError(
                f"{where}: no recording {key!r} in the workspace (use a recording id "
                "or the file name of its first chapter)"
            )
        rec_id = names[key]
        task = str(row.get("task") or "").strip()
        f0, f1 = _cell(row, "start_frame", where), _cell(row, "stop_frame", where)
        t0, t1 = _cell(row, "start_s", where), _cell(row, "end_s", where)
        if f0 is not None and f1 is not None:
            if f0 != int(f0) or f1 != int(f1):
                raise ConfigError(f"{where}: frame numbers must be whole numbers")
            start, stop = int(f0), int(f1)
            if stop <= start:
                why = f"csv line {line}: stop_frame {stop} is not after start_frame {start}"
                out.dropped.append(Dropped(rec_id, None, None, why))
                continue
        elif t0 is not None and t1 is not None:
            if t1 <= t0:
                out.dropped.append(
                    Dropped(rec_id, t0, t1, f"csv line {line}: end is not after start")
                )
                continue
            if rec_id not in times_cache:
                times_cache[rec_id] = ws.frame_times_s(rec_id)
            start, stop = frames_for_times(times_cache[rec_id], t0, t1)  # type: ignore[arg-type]
        else:
            raise ConfigError(f"{where}: give start_s,end_s or start_frame,stop_frame")
        out.candidates.append(Candidate(rec_id, start, stop, task=task, label=f"csv line {line}"))
    return out
