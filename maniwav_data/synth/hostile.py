"""Classes of hostile inputs, generated and run through the CLI, with their contract checked.

Each class function builds its inputs deterministically under a folder, runs ``maniwav``
in a subprocess per case (its peak memory measured by the child itself, pool workers
included) and returns one :class:`Case` per input: ``refused`` (a one-line error, the exit
code it should have) or ``ok`` (and the output is right), or a ``violation`` saying how
the contract broke: an internal error or traceback, a hang (timeout), a silently wrong
output, peak memory over :data:`MEMORY_LIMIT_MIB`, a source changed. tests/
test_hostile_classes.py runs each class small; ``benchmarks/bench_fuzz.py --classes``
prints the counts per class.

Classes: :func:`odd_sources` (FIFOs, folders, symlink loops, dangling links, unreadable
files and odd names given as ``.MP4``), :func:`killed_exports` (``kill -9`` of every
export format, then a re-run), :func:`tiny_episodes` (0- and 1-frame episodes in every
format, ``--include-augmented`` in MCAP and LeRobot), :func:`damaged_training_exports`
(truncated, bit-flipped and replaced chunks of a umi-zarr export, re-zipped with valid
CRCs, into the torch loader) and :func:`full_disk` (every stage and export format on a
small filesystem, with ``--force`` over an earlier result; needs root to mount it).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

MEMORY_LIMIT_MIB = 1024
TIME_LIMIT_S = 120
FORMATS = ("parquet", "umi-zarr", "lerobot", "mcap")

# run the CLI and report the peak RSS of this process (VmHWM: ru_maxrss would keep the
# parent's from before the exec) and of its waited-for children (pool workers)
_CHILD = (
    "import resource, sys\n"
    "from maniwav_cli.app import main\n"
    "code = main(sys.argv[1:])\n"
    "own = next(int(x.split()[1]) for x in open('/proc/self/status') if x.startswith('VmHWM'))\n"
    "peak = max(own, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n"
    "sys.stderr.write(f'\\nPEAK_KIB {peak}\\n')\n"
    "sys.exit(code)\n"
)
_TEMPORARY = re.compile(r"\.(tmp|old|shard)-\d+")


@dataclass(frozen=True)
class Case:
    """One hostile input's outcome."""

    cls: str
    name: str
    outcome: str  # "refused" or "ok"
    violation: str | None = None
    peak_mib: float = 0.0


@dataclass(frozen=True)
class CliRun:
    code: int
    stdout: str
    stderr: str
    peak_mib: float
    timed_out: bool


def run_cli(args: list[str], timeout_s: float = TIME_LIMIT_S, **popen: Any) -> CliRun:
    """``maniwav ARGS`` in a subprocess; a hang is reported (``timed_out``), not waited on."""
    env = {**os.environ, "MALLOC_ARENA_MAX": "2", "OMP_NUM_THREADS": "1"}
    try:
        done = subprocess.run(
            [sys.executable, "-c", _CHILD, *args],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            env=env,
            **popen,
        )
    except subprocess.TimeoutExpired as err:
        return CliRun(-1, str(err.stdout or ""), str(err.stderr or ""), 0.0, True)
    peak = 0.0
    lines = []
    for line in done.stderr.splitlines():
        if line.startswith("PEAK_KIB "):
            peak = int(line.split()[1]) / 1024
        elif line:
            lines.append(line)
    return CliRun(done.returncode, done.stdout, "\n".join(lines), peak, False)


def _contract(cls: str, name: str, run: CliRun, expect_codes: tuple[int, ...]) -> Case:
    """The generic part of every case's contract, from one CLI run."""
    outcome = "ok" if run.code == 0 else "refused"
    problem = None
    if run.timed_out:
        problem = "hang (timed out)"
    elif run.code == 70 or "Traceback" in run.stderr or "internal error" in run.stderr:
        problem = f"internal error: {run.stderr[-300:]}"
    elif run.code not in expect_codes:
        problem = f"exit {run.code}, expected one of {expect_codes}: {run.stderr[-300:]}"
    elif run.peak_mib > MEMORY_LIMIT_MIB:
        problem = f"peak memory {run.peak_mib:.0f} MiB"
    elif run.code != 0:
        errors = [line for line in run.stderr.splitlines() if line.startswith("ERROR")]
        if len(errors) != 1:
            problem = f"not one ERROR line: {run.stderr[-300:]}"
    return Case(cls, name, outcome, problem, run.peak_mib)


def _digest(paths: list[Path]) -> dict[str, str]:
    out = {}
    for p in paths:
        if p.is_file() and not p.is_symlink() and os.access(p, os.R_OK):
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def temporaries(root: Path) -> list[str]:
    """Our temporaries (``.NAME.tmp-PID-*`` and the like) left under ``root``."""
    return sorted(p.name for p in root.rglob(".*") if _TEMPORARY.search(p.name))


def tree(root: Path, skip: Callable[[str], bool] = lambda rel: False) -> dict[str, bytes]:
    """``{relative path: bytes}`` of the files under ``root`` (``""`` for a file)."""
    if root.is_file():
        return {"": root.read_bytes()}
    return {
        rel: p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not skip(rel := p.relative_to(root).as_posix())
    }


# --------------------------------------------------------------------------- odd sources


def _distinct_copy(good: Path, dest: Path, n: int) -> None:
    """A copy of ``good`` with a trailing MP4 ``free`` box of ``n + 1`` bytes: the same
    recording to every reader, but not byte-identical, so ingest (which knows recordings
    by content) takes each as a recording of its own rather than a duplicate."""
    shutil.copyfile(good, dest)
    with dest.open("ab") as fh:
        fh.write((9 + n).to_bytes(4, "big") + b"free" + bytes(n + 1))


def odd_sources(folder: Path, good: Path) -> list[Case]:
    """FIFOs, folders, symlink loops, dangling links, unreadable files and odd names given
    as ``.MP4``, each named on the command line beside a good recording (a copy of
    ``good``), then all in one folder. The good one must be ingested every time; each bad
    one fails alone with a one-line reason naming it; sources stay unchanged."""
    src = folder / "odd"
    src.mkdir(parents=True)
    shutil.copyfile(good, src / "GOOD.MP4")
    os.mkfifo(src / "fifo.MP4")
    (src / "folder.MP4").mkdir()
    (src / "loop.MP4").symlink_to(src / "loop.MP4")
    (src / "dangling.MP4").symlink_to(src / "nowhere.MP4")
    unreadable = src / "unreadable.MP4"
    _distinct_copy(good, unreadable, 0)
    unreadable.chmod(0)
    (src / "empty.MP4").write_bytes(b"")
    (src / "text.MP4").write_text("not a video\n")
    odd_names = ["sp ace.MP4", "ünïcode.MP4", "-dash.MP4", "semi;colon.MP4"]
    for n, name in enumerate(odd_names, start=1):
        _distinct_copy(good, src / name, n)
    before = _digest(sorted(src.iterdir()))
    cases: list[Case] = []
    # what each must give beside the good recording: "both" ingested; "alone" the good
    # one ingested and this one failed, named; "missing": a source that is not there
    # (a link to nowhere or to itself) refuses the run before any work (exit 2), named
    expect = {
        "fifo.MP4": "alone",
        "empty.MP4": "alone",
        "text.MP4": "alone",
        "loop.MP4": "missing",
        "dangling.MP4": "missing",
        "folder.MP4": "good",  # a folder source, searched: it holds nothing
        # root reads a mode-000 file: there it is an ordinary good recording
        "unreadable.MP4": "both" if os.geteuid() == 0 else "alone",
        **dict.fromkeys(odd_names, "both"),
    }
    for name, want in expect.items():
        ws = folder / f"ws-{len(cases)}"
        run = run_cli(["ingest", "-o", str(ws), "-q", "--", str(src / name), str(src / "GOOD.MP4")])
        codes = {"both": (0,), "good": (0,), "alone": (1, 2), "missing": (2,)}[want]
        case = _contract("odd_sources", name, run, codes)
        if case.violation is None:
            case = replace(case, violation=_odd_check(ws, src / name, run, want))
        cases.append(case)
    root = os.geteuid() == 0
    ws = folder / "ws-folder"
    run = run_cli(["ingest", str(src), "-o", str(ws), "-q"])
    case = _contract("odd_sources", "all in one folder", run, (0, 1))
    if case.violation is None:
        case = replace(case, violation=_folder_check(ws, 1 + len(odd_names) + root))
    cases.append(case)
    if _digest(sorted(src.iterdir())) != before:
        cases.append(Case("odd_sources", "sources", "ok", "a source was modified"))
    unreadable.chmod(0o644)
    return cases


def _ok_ids(ws: Path) -> list[str]:
    manifest = ws / "manifest.json"
    if not manifest.exists():
        return []
    doc = json.loads(manifest.read_text())
    return [r["recording_id"] for r in doc["recordings"] if r["status"] == "ok"]


def _odd_check(ws: Path, path: Path, run: CliRun, want: str) -> str | None:
    ok = _ok_ids(ws)
    n = {"both": 2, "good": 1, "alone": 1, "missing": 0}[want]
    if len(ok) != n:
        return f"{len(ok)} recordings ingested ({ok}), expected {n}"
    if run.code and not any(str(path) in line for line in run.stderr.splitlines()):
        return f"the error does not name {path}: {run.stderr[-200:]}"
    return None


def _folder_check(ws: Path, n_good: int) -> str | None:
    ok = _ok_ids(ws)
    return None if len(ok) == n_good else f"{len(ok)} recordings ingested, expected {n_good}"


# ----------------------------------------------------------------------- killed exports


def _export_args(ws: Path, fmt: str, out: Path, *extra: str) -> list[str]:
    return ["export", str(ws), "-f", fmt, "-o", str(out), "-q", *extra]


_VOLATILE = re.compile(rb'"created_utc": ?"[^"]*"')


def _same_export(a: Path, b: Path) -> bool:
    """Two exports of the same plan hold the same bytes, but for their creation time (an
    MCAP file, whose records carry it in checksummed chunks, by its messages; a Parquet
    file, whose metadata holds it, by its table)."""
    ta, tb = tree(a), tree(b)
    if ta.keys() != tb.keys():
        return False
    for k in ta:
        if k.endswith(".mcap"):
            if _mcap_messages(a / k) != _mcap_messages(b / k):
                return False
        elif k.endswith(".parquet"):  # its metadata holds the export info, base64-encoded
            import pyarrow.parquet as pq

            if not pq.read_table(a / k).equals(pq.read_table(b / k)):
                return False
        elif _VOLATILE.sub(b"", ta[k]) != _VOLATILE.sub(b"", tb[k]):
            return False
    return True


def _mcap_messages(path: Path) -> list[tuple[str, int, bytes]]:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        reader = make_reader(fh)
        return [(ch.topic, m.log_time, m.data) for _s, ch, m in reader.iter_messages()]


def killed_exports(ws: Path, folder: Path, delays_s: tuple[float, ...] = (0.0, 0.3)) -> list[Case]:
    """``kill -9`` of every export format ``delays_s`` after its temporary output appears,
    then the same export again: it must succeed, leave no temporaries and equal an export
    never interrupted."""
    cases = []
    for fmt in FORMATS:
        clean = folder / f"clean-{fmt}"
        run = run_cli(_export_args(ws, fmt, clean))
        if run.code != 0:
            cases.append(Case("killed_exports", f"{fmt} clean", "refused", run.stderr[-300:]))
            continue
        for delay in delays_s:
            out = folder / f"killed-{fmt}-{delay}"
            child = subprocess.Popen(
                [sys.executable, "-c", _CHILD, *_export_args(ws, fmt, out)],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,  # its pool workers are killed with it
            )
            # killed while it writes: once its temporary output is there, then ``delay``
            deadline = time.monotonic() + TIME_LIMIT_S
            while not temporaries(folder) and child.poll() is None:
                if time.monotonic() > deadline:
                    break
                time.sleep(0.02)
            time.sleep(delay)
            with _suppress_lookup():
                os.killpg(child.pid, signal.SIGKILL)
            child.wait()
            time.sleep(1.2)  # pool workers exit within a second of their parent
            run = run_cli(_export_args(ws, fmt, out, "--force"))
            case = _contract("killed_exports", f"{fmt} killed at {delay} s", run, (0,))
            if case.violation is None:
                if temporaries(folder):
                    case = replace(case, violation=f"temporaries left: {temporaries(folder)}")
                elif not _same_export(out, clean):
                    case = replace(case, violation="the re-run differs from a clean export")
            cases.append(case)
    return cases


def _suppress_lookup() -> contextlib.suppress:
    return contextlib.suppress(ProcessLookupError)  # done before the kill: still re-run


# ------------------------------------------------------------------------ tiny episodes


def tiny_episodes(ws_one_frame: Path, ws_zero_frame: Path, folder: Path) -> list[Case]:
    """Every format from a workspace whose episodes have 1 frame (and 2), and, augmented,
    with ``--include-augmented`` in MCAP and LeRobot: each exports with exactly those
    frames. A 0-frame episode is refused in every format, naming it."""
    cases = []
    expected = _episode_frames(ws_one_frame)
    augmented = (ws_one_frame / "augment").is_dir()
    for fmt in FORMATS:
        for extra in ([], ["--include-augmented"]) if augmented else ([],):
            if extra and fmt not in ("mcap", "lerobot"):
                continue
            name = f"{fmt} 1-frame{' augmented' if extra else ''}"
            out = folder / f"tiny-{fmt}{'-aug' if extra else ''}"
            run = run_cli(_export_args(ws_one_frame, fmt, out, *extra))
            case = _contract("tiny_episodes", name, run, (0,))
            if case.violation is None:
                copies = _copies(ws_one_frame) if extra else 0
                want = [n for n in expected for _ in range(1 + copies)]
                got = _exported_frames(fmt, out)
                if got is not None and sorted(got) != sorted(want):
                    case = replace(case, violation=f"episode frames {got}, expected {want}")
            cases.append(case)
        out = folder / f"zero-{fmt}"
        run = run_cli(_export_args(ws_zero_frame, fmt, out))
        case = _contract("tiny_episodes", f"{fmt} 0-frame", run, (4,))
        if case.violation is None and "has no frames" not in run.stderr:
            case = replace(case, violation=f"not refused as empty: {run.stderr[-200:]}")
        cases.append(case)
    return cases


def _episode_frames(ws: Path) -> list[int]:
    import pyarrow.parquet as pq

    table = pq.read_table(ws / "episodes.parquet").to_pydict()
    return [b - a for a, b in zip(table["start_frame"], table["stop_frame"], strict=True)]


def _copies(ws: Path) -> int:
    doc = json.loads((ws / "augment" / "augment.json").read_text())
    return int(doc["episodes"][0]["copies"])


def _exported_frames(fmt: str, out: Path) -> list[int] | None:
    """Frames per episode as the export's own metadata says (None: not checked here)."""
    if fmt == "lerobot":
        import pyarrow.parquet as pq

        files = sorted((out / "meta" / "episodes").rglob("*.parquet"))
        rows = pq.read_table(files).to_pydict() if files else {}
        return [int(n) for n in rows.get("length", [])]
    if fmt == "umi-zarr":
        ends = np.frombuffer((out / "meta" / "episode_ends" / "0").read_bytes(), "<i8")
        return np.diff(np.concatenate([[0], ends])).astype(int).tolist()
    if fmt in ("mcap", "parquet"):  # the export info beside the files
        info = json.loads((out / "export_info.json").read_text())
        return [int(e["n_frames"]) for e in info["episodes"]]
    return None


# ---------------------------------------------------------------- damaged training exports


def damaged_training_exports(export: Path, folder: Path, max_keys: int = 12) -> list[Case]:
    """Chunks of a umi-zarr export folder (``export``) cut to half, with one bit flipped,
    or replaced by another chunk of the same array, each in a ZIP rebuilt with valid
    CRC-32s: the torch loader must refuse every one by key, reading the whole dataset.

    The cases run in a fresh process, whose peak memory is theirs alone (in the caller's
    process it would be whatever the caller peaked at before, a test suite's for one).
    """
    code = (
        "import dataclasses, json, sys\n"
        "from pathlib import Path\n"
        "from maniwav_data.synth.hostile import _damaged_training_exports_here\n"
        "cases = _damaged_training_exports_here(Path(sys.argv[1]), Path(sys.argv[2]), "
        "int(sys.argv[3]))\n"
        "print(json.dumps([dataclasses.asdict(c) for c in cases]))\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", code, str(export), str(folder), str(max_keys)],
        capture_output=True,
        text=True,
        timeout=TIME_LIMIT_S * 2 * max_keys,
    )
    if run.returncode != 0:
        tail = run.stderr.strip().splitlines()[-1:] or ["no output"]
        return [Case("damaged_training_exports", "reader process", "ok", f"died: {tail[0]}")]
    return [Case(**doc) for doc in json.loads(run.stdout.strip().splitlines()[-1])]


def _damaged_training_exports_here(export: Path, folder: Path, max_keys: int) -> list[Case]:
    """:func:`damaged_training_exports` in this process (its peak memory is this
    process's: VmHWM, as :data:`_CHILD` reads it; ru_maxrss keeps the parent's from
    before the exec)."""

    from maniwav_data.errors import ManiwavError
    from maniwav_data.torch.store import ExportReader

    keys = sorted(
        p.relative_to(export).as_posix()
        for p in export.rglob("*")
        if p.is_file() and not p.name.startswith(".") and p.name[0].isdigit()
    )
    folder.mkdir(parents=True, exist_ok=True)
    step = max(1, len(keys) // max_keys)
    picked = keys[::step][:max_keys]
    cases = []
    for i, key in enumerate(picked):
        data = (export / key).read_bytes()
        sibling = next(
            (k for k in keys if k != key and k.rsplit("/", 1)[0] == key.rsplit("/", 1)[0]), None
        )
        kinds: dict[str, bytes] = {"cut": data[: len(data) // 2]}
        flipped = bytearray(data)
        flipped[len(data) // 2] ^= 0x10
        kinds["bit-flip"] = bytes(flipped)
        if sibling is not None and (export / sibling).read_bytes() != data:
            kinds["replaced"] = (export / sibling).read_bytes()
        for kind, damaged in kinds.items():
            out = folder / f"damaged-{i}-{kind}.zarr.zip"
            _rezip(export, out, {key: damaged})
            name = f"{key} {kind}"
            try:
                with ExportReader(out) as reader:
                    _read_everything(reader)
                cases.append(Case("damaged_training_exports", name, "ok", "served damaged data"))
            except ManiwavError as err:
                line = err.one_line()
                problem = None if key in line and "\n" not in line else f"error: {line}"
                cases.append(Case("damaged_training_exports", name, "refused", problem))
            except Exception as err:  # anything else is an internal error
                problem = f"internal error {type(err).__name__}: {err}"
                cases.append(Case("damaged_training_exports", name, "refused", problem))
            out.unlink()
    status = Path("/proc/self/status").read_text().splitlines()
    peak = next(int(x.split()[1]) for x in status if x.startswith("VmHWM")) / 1024
    return [replace(c, peak_mib=peak) for c in cases]


def _rezip(folder: Path, out: Path, replace_keys: dict[str, bytes]) -> None:
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_STORED) as zf:
        for f in sorted(folder.rglob("*")):
            name = f.relative_to(folder).as_posix()
            if f.is_file():
                zf.writestr(name, replace_keys.get(name, f.read_bytes()))


def _read_everything(reader: Any) -> None:
    """Every array of the export, whole (images decoded frame by frame)."""
    reader.frames(np.arange(reader.n_frames))
    for name in reader.info["format_details"]["frame_arrays"]:
        if name != "camera0_rgb" and reader.has_array(f"data/{name}"):
            reader.rows(name)
    for channel in reader.channel_names:
        n = int(reader.audio_episode_ends[-1]) if len(reader.audio_episode_ends) else 0
        reader.audio(channel, 0, n)


# ---------------------------------------------------------------------------- full disk


class SmallFs:
    """A mounted size-limited tmpfs at ``root``; :meth:`leave` fills it to leave a few
    bytes free. ``RLIMIT_FSIZE`` limits each file and a monkeypatched ENOSPC one call; a
    filesystem really full fails every writer (FFmpeg, libsndfile, matplotlib, zarr,
    pyarrow) as a user's disk does, at whatever byte it is writing."""

    FILLER = "filler.bin"

    def __init__(self, root: Path) -> None:
        self.root = root

    def free_bytes(self) -> int:
        return shutil.disk_usage(self.root).free

    def leave(self, n_bytes: int) -> None:
        filler = self.root / self.FILLER
        filler.unlink(missing_ok=True)
        size = max(0, self.free_bytes() - n_bytes)
        fd = os.open(filler, os.O_WRONLY | os.O_CREAT, 0o644)
        try:
            if size:
                os.posix_fallocate(fd, 0, size)
        finally:
            os.close(fd)

    def empty(self) -> None:
        (self.root / self.FILLER).unlink(missing_ok=True)


@contextmanager
def small_fs(where: Path, size_mb: int = 20) -> Iterator[SmallFs | None]:
    """A ``size_mb`` tmpfs mounted at ``where``; None where it cannot be (needs root)."""
    where.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or shutil.which("mount") is None:
        yield None
        return
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(where)],
        capture_output=True,
    )
    if mounted.returncode != 0:
        yield None
        return
    try:
        yield SmallFs(where)
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


def full_disk(
    ws: Path, fs: SmallFs, esc50: Path, cache: Path, left: tuple[float, ...]
) -> list[Case]:
    """Every writing stage and export format on ``fs``, over an earlier good result with
    ``--force``, with each fraction ``left`` of that result's size free: each must exit
    with the disk-full error and its code, keep the earlier result byte for byte and
    leave no temporaries."""
    from maniwav_data.errors import ExportError, StorageError

    work = fs.root / "ws"
    shutil.copytree(ws, work)
    aug = ["augment", str(work), "--esc50", str(esc50), "--copies", "2", "-j", "1", "-q"]
    aug += ["--cache-dir", str(cache)]
    runs: list[tuple[str, list[str], Path, int]] = [
        ("report", ["report", str(work), "-o", str(fs.root / "report"), "-q"],
         fs.root / "report", StorageError.exit_code),
        ("augment", aug, work / "augment", StorageError.exit_code),
    ]  # fmt: skip
    for fmt in FORMATS:
        out = fs.root / "out" / f"dataset-{fmt}"
        runs.append((f"export {fmt}", _export_args(work, fmt, out), out, ExportError.exit_code))
    cases: list[Case] = []
    for name, args, result, code in runs:
        first = run_cli(args)
        if first.code != 0:
            cases.append(Case("full_disk", f"{name} first run", "refused", first.stderr[-300:]))
            continue
        before = tree(result)
        size = sum(len(v) for v in before.values())
        for frac in left:
            fs.leave(int(size * frac))
            try:
                # report replaces its own output; the others need --force to
                run = run_cli(args if name == "report" else [*args, "--force"])
            finally:
                fs.empty()
            case = _contract("full_disk", f"{name} with {frac:.0%} left", run, (code,))
            if case.violation is None:
                line = next(x for x in run.stderr.splitlines() if x.startswith("ERROR"))
                if "disk full" not in line or _TEMPORARY.search(line):
                    case = replace(case, violation=f"error line: {line}")
                elif tree(result) != before:
                    case = replace(case, violation="the earlier result was changed")
                elif temporaries(fs.root):
                    case = replace(case, violation=f"temporaries left: {temporaries(fs.root)}")
            cases.append(case)
    return cases


def counts(cases: list[Case]) -> dict[str, dict[str, Any]]:
    """Per class: cases, refused, ok, violations and the largest peak memory (MiB)."""
    out: dict[str, dict[str, Any]] = {}
    for c in cases:
        row = out.setdefault(
            c.cls, {"cases": 0, "refused": 0, "ok": 0, "violations": 0, "peak_mib": 0.0}
        )
        row["cases"] += 1
        row[c.outcome] += 1
        row["violations"] += c.violation is not None
        row["peak_mib"] = max(row["peak_mib"], c.peak_mib)
    return out
