"""The command line as people expect it (issue 15): fast start, results on stdout and logs
on stderr, ``-q``, ``--json`` with a schema, Ctrl-C, ``NO_COLOR``, ``-V``, completion,
``--debug`` anywhere, one set of argument names, messages in option names.

Most tests run the real ``maniwav`` entry point in a subprocess (what a shell sees: file
descriptors, no terminal, signals); the workspace is ingested from the real GoPro fixtures.
"""

from __future__ import annotations

import json
import os
import pty
import select
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

from maniwav_data.store.schema import validate

PROJECT_ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("scipy", "matplotlib", "librosa", "zarr", "pandas")
COMMANDS = (
    "ingest",
    "demo",
    "calibrate-latency",
    "split",
    "augment",
    "build-noise-bank",
    "export",
    "report",
)


def maniwav(
    *args: str, cwd: Path | None = None, env: dict[str, str] | None = None, timeout: float = 600
) -> subprocess.CompletedProcess[str]:
    """``maniwav ARGS`` as a shell runs it (stdout and stderr are pipes, not a terminal)."""
    return subprocess.run(
        [sys.executable, "-m", "maniwav_cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env={**os.environ, **(env or {})},
        timeout=timeout,
    )


def summary_of(proc: subprocess.CompletedProcess[str]) -> dict:
    """The one JSON object on stdout, validated against schemas/cli_summary.schema.json."""
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stdout
    document = json.loads(lines[0])
    validate(document, "cli_summary")
    assert document["exit_code"] == proc.returncode
    return document


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory, gopro_dir: Path) -> Path:
    """The real GoPro fixtures, ingested and split through the CLI."""
    root = tmp_path_factory.mktemp("cli")
    proc = maniwav("ingest", str(gopro_dir), "-o", str(root / "ws"), "--json")
    assert proc.returncode == 0, proc.stderr
    result = summary_of(proc)["result"]
    assert sorted(result["ingested"]) == ["gopro-hero7", "gopro-max-heromode"]
    assert result["failed"] == [] and result["recordings"] == 2
    assert maniwav("split", str(root / "ws"), "-q").returncode == 0
    return root / "ws"


# -- start-up ------------------------------------------------------------------------


@pytest.mark.parametrize("args", [["--help"], ["--version"], ["-V"], ["export", "--help"]])
def test_help_and_version_import_no_stage_libraries(args: list[str]):
    probe = (
        "import sys\n"
        "from maniwav_cli.app import main\n"
        f"code = main({args!r})\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in %r)\n"
        "sys.stderr.write('HEAVY=' + ','.join(heavy))\n"
        "sys.exit(code)\n" % (HEAVY,)
    )
    proc = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.endswith("HEAVY="), proc.stderr  # none of them imported
    if args[0] in ("--version", "-V"):
        assert proc.stdout.strip() == "maniwav-data 0.1.0"


@pytest.mark.parametrize(
    "args", [["--json", "--version"], ["--version", "--json"], ["-V", "--json"]]
)
def test_version_with_json_is_the_summary_object(args: list[str]):
    from maniwav_data import __version__

    proc = maniwav(*args)
    assert proc.returncode == 0, proc.stderr
    document = summary_of(proc)  # schemas/cli_summary.schema.json
    assert document["command"] == "version" and document["status"] == "ok"
    assert document["result"] == {"name": "maniwav-data", "version": __version__}


def test_a_quiet_ingest_imports_only_what_ingest_uses(tmp_path: Path, gopro_dir: Path):
    # ingest of one file is mostly start-up: stage libraries, and rich with -q, are not loaded;
    # nor is pydantic (Typer 0.29's option coercion; pyproject.toml pins Typer below it)
    unused = (
        "scipy",
        "matplotlib",
        "librosa",
        "pandas",
        "pyarrow",
        "rich",
        "joblib",
        "soundfile",
        "pydantic",
    )
    ws = tmp_path / "ws"
    probe = (
        "import sys\n"
        "from maniwav_cli.app import main\n"
        f"code = main(['ingest', {str(gopro_dir / 'hero7.mp4')!r}, '-o', {str(ws)!r}, '-q'])\n"
        "loaded = sorted({m.split('.')[0] for m in sys.modules} & set(%r))\n"
        "sys.stderr.write('LOADED=' + ','.join(loaded))\n"
        "sys.exit(code)\n" % (unused,)
    )
    proc = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.endswith("LOADED="), proc.stderr
    assert proc.stdout == ""
    manifest = json.loads((ws / "manifest.json").read_text())
    assert [r["status"] for r in manifest["recordings"]] == ["ok"]


@pytest.mark.parametrize("user_threads", [None, "2"])
def test_ingest_runs_openblas_on_one_thread_unless_told(
    tmp_path: Path, gopro_dir: Path, user_threads: str | None
):
    # ingest does no linear algebra: cli/ingest.py asks for one OpenBLAS thread before numpy
    # is imported (a thread per core spins at import); a user's OPENBLAS_NUM_THREADS wins
    pytest.importorskip("threadpoolctl")
    probe = (
        "import sys, threadpoolctl\n"
        "from maniwav_cli.app import main\n"
        f"code = main(['ingest', {str(gopro_dir / 'hero7.mp4')!r}, '-o', "
        f"{str(tmp_path / 'ws')!r}, '-q'])\n"
        "blas = [p['num_threads'] for p in threadpoolctl.threadpool_info() "
        "if p['internal_api'] == 'openblas']\n"
        "sys.stderr.write('THREADS=%s' % blas)\n"
        "sys.exit(code)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if user_threads:
        env["OPENBLAS_NUM_THREADS"] = user_threads
    proc = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, env=env
    )
    assert proc.returncode == 0, proc.stderr
    threads = proc.stderr.rpartition("THREADS=")[2]
    if threads == "[]":
        pytest.skip("numpy here is not built on OpenBLAS")
    assert threads == f"[{user_threads or 1}]"


def test_the_command_table_names_each_command_and_its_module():
    # a run of one command registers only its module (cli/app.py COMMANDS): the table must
    # hold every command, in help order, each with the module that defines it
    probe = (
        "import json, sys\n"
        "from maniwav_cli.app import COMMANDS, _register, app\n"
        "_register('report')\n"  # one first, as a run of `maniwav report` does
        "one = [c.name for c in app.registered_commands]\n"
        "_register()\n"
        "every = [(c.name, c.callback.__module__) for c in app.registered_commands]\n"
        "print(json.dumps({'one': one, 'every': every, 'table': COMMANDS}))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    found = json.loads(proc.stdout)
    assert found["one"] == ["report"]
    assert found["every"] == [[n, f"maniwav_cli.{m}"] for n, m in found["table"].items()]
    assert set(found["table"]) >= set(COMMANDS)
    help_text = maniwav("--help").stdout
    listed = [n for n in found["table"] if f"  {n} " in help_text]
    assert listed == list(found["table"])
    assert [help_text.index(f"  {n} ") for n in listed] == sorted(
        help_text.index(f"  {n} ") for n in listed
    )


def test_every_help_has_examples_one_default_and_no_type_noise():
    for name in COMMANDS:
        proc = maniwav(name, "--help")
        assert proc.returncode == 0, proc.stderr
        text = proc.stdout
        usage = text.splitlines()[0]
        assert usage.startswith(f"Usage: maniwav {name} ") and "{" not in usage, usage
        assert "Examples:" in text and f"maniwav {name}" in text.split("Examples:")[1]
        assert "<bool>" not in text and "[default:" not in text, name
        for option in ("--json", "--quiet", "--debug"):
            assert option in text, (name, option)


def test_completion_is_typers():
    proc = maniwav("--show-completion", "bash")
    assert proc.returncode == 0 and "_maniwav_completion" in proc.stdout, proc.stderr
    env = {"_MANIWAV_COMPLETE": "complete_bash", "COMP_WORDS": "maniwav exp", "COMP_CWORD": "1"}
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; sys.argv[0] = 'maniwav'; "
            "from maniwav_cli.app import main; sys.exit(main())",
        ],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=120,
    )
    assert done.stdout.split() == ["export"], done.stdout + done.stderr


# -- errors, --debug, -q, NO_COLOR -----------------------------------------------------


@pytest.mark.parametrize("where", ["before", "after"])
def test_debug_is_accepted_before_or_after_the_subcommand(tmp_path: Path, where: str):
    missing = str(tmp_path / "nowhere")
    args = ["--debug", "split", missing] if where == "before" else ["split", missing, "--debug"]
    proc = maniwav(*args)
    assert proc.returncode == 4 and "Traceback (most recent call last)" in proc.stderr
    plain = maniwav("split", missing)
    assert plain.returncode == 4 and "Traceback" not in plain.stderr
    assert plain.stderr.count("\n") == 1 and plain.stderr.startswith(f"ERROR: {missing}")
    assert plain.stdout == ""


def test_errors_are_one_unwrapped_line_off_a_terminal(tmp_path: Path):
    deep = tmp_path / ("a-rather-long-folder-name-" * 6) / "workspace"  # > 80 columns
    proc = maniwav("split", str(deep), env={"COLUMNS": "40"})
    assert proc.returncode == 4
    [line] = proc.stderr.splitlines()
    assert str(deep) in line


def test_messages_name_the_cli_options(workspace: Path):
    proc = maniwav("augment", str(workspace), "--p-background", "2")
    assert proc.returncode == 2
    assert "--p-background must be in [0, 1]" in proc.stderr and "p_background" not in proc.stderr
    proc = maniwav("export", str(workspace), "-f", "umi-zarr", "--image-size", "223")
    assert proc.returncode == 2 and "--image-size must be even" in proc.stderr, proc.stderr


def test_decode_mode_reaches_the_decoder_and_is_recorded(workspace: Path, tmp_path: Path):
    """``--decode``: on the real GoPro streams (deblocked H.264, 848x480, a 2.1x reduction to
    224 px) ``auto`` decodes exactly, where skipping the deblocking would show; ``fast``
    skips it (the frames differ, drifting until the next keyframe); the export says which."""
    import maniwav_data.export.umi_zarr  # noqa: F401  (registers UMI's JPEG and JPEG XL codecs)

    arrays = {}
    for mode, recorded in (("auto", None), ("exact", False), ("fast", True)):
        out = tmp_path / f"{mode}.zarr"
        # --latency: no export_calibration finding for the report test on this workspace
        proc = maniwav(
            "export", str(workspace), "-f", "umi-zarr", "-o", str(out), "-e", "0", "-q",
            "--decode", mode, "--latency", "0",
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        root = zarr.open_group(out, mode="r")
        info = dict(root.attrs)["maniwav_export"]
        validate(info, "export")
        assert info["images"] == {
            "size_px": 224,
            "decode_skip_loop_filter": recorded,
            "min_reduction_to_skip": 4,
        }
        arrays[mode] = root["data/camera0_rgb"][:].astype(np.float64)
    assert len(arrays["auto"]) > 30
    np.testing.assert_array_equal(arrays["auto"], arrays["exact"])
    mse = np.mean((arrays["fast"] - arrays["exact"]) ** 2, axis=(1, 2, 3))
    assert mse.max() > 0  # the mode reached the decoder
    assert 10 * np.log10(255.0**2 / mse.max()) < 40.0  # why auto does not skip here


def _on_a_terminal(args: list[str], env: dict[str, str]) -> str:
    """stderr of ``maniwav ARGS`` when it is a terminal (a pty)."""
    controller, terminal = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "maniwav_cli", *args],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=terminal,
        env={**{k: v for k, v in os.environ.items() if k != "NO_COLOR"}, **env},
    )
    os.close(terminal)
    chunks = []
    while True:
        ready, _, _ = select.select([controller], [], [], 60)
        if not ready:
            break
        try:
            data = os.read(controller, 4096)
        except OSError:  # the other end closed
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=60)
    os.close(controller)
    return b"".join(chunks).decode()


def test_errors_are_red_on_a_terminal_unless_no_color(tmp_path: Path):
    args = ["split", str(tmp_path / "nowhere")]
    coloured = _on_a_terminal(args, {"TERM": "xterm-256color"})
    assert "ERROR:" in coloured and "\x1b[" in coloured  # the check can fail
    plain = _on_a_terminal(args, {"TERM": "xterm-256color", "NO_COLOR": "1"})
    assert "ERROR:" in plain and "\x1b[" not in plain


# -- stdout, stderr, -q, --json ---------------------------------------------------------


def test_results_go_to_stdout_and_quiet_prints_nothing_else(workspace: Path):
    proc = maniwav("split", str(workspace))
    assert proc.returncode == 0
    assert proc.stdout.startswith("2 episodes from 2 recordings by file") and proc.stderr == ""
    assert f"-> {workspace / 'episodes.parquet'}" in proc.stdout  # one line, path whole
    quiet = maniwav("split", str(workspace), "-q")
    assert quiet.returncode == 0 and quiet.stdout == "" and quiet.stderr == ""


def test_report_json_to_a_pipe_replaces_the_html_report_with_a_note(
    workspace: Path, tmp_path: Path
):
    out = tmp_path / "report"
    html = maniwav("report", str(workspace), "-o", str(out), "--thumbnails", "1", "-j", "1")
    assert html.returncode == 0, html.stderr
    assert "0 errors, 1 warning, " in html.stdout  # plural forms (the fixtures: one warning)
    assert (out / "index.html").is_file()
    # `| jq` gets the report and nothing else
    piped = maniwav("report", str(workspace), "-o", str(out), "-f", "json")
    assert piped.returncode == 0
    report = json.loads(piped.stdout)
    validate(report, "report")
    assert report["format"] == "json"
    # the pages of the older run would contradict report.json: removed, and said so
    assert sorted(p.name for p in out.iterdir()) == ["report.json"]
    assert "note: removed the HTML pages" in piped.stderr
    assert json.loads((out / "report.json").read_text())["format"] == "json"
    quiet = maniwav("report", str(workspace), "-o", str(out), "-f", "json", "-q")
    assert quiet.returncode == 0 and quiet.stderr == "" and json.loads(quiet.stdout)
    summary = summary_of(maniwav("report", str(workspace), "-o", str(out), "-f", "json", "--json"))
    assert summary["status"] == "ok" and summary["result"]["counts"] == report["counts"]


def test_every_command_has_json_and_a_failure_is_one_object(workspace: Path, tmp_path: Path):
    for name in COMMANDS:
        assert "--json" in maniwav(name, "--help").stdout
    split = summary_of(maniwav("split", str(workspace), "--json"))
    assert split["command"] == "split" and split["result"]["episodes"] == [
        "gopro-hero7-e000",
        "gopro-max-heromode-e000",
    ]
    error = maniwav("export", str(tmp_path / "nowhere"), "-f", "parquet", "--json")
    document = summary_of(error)
    assert document["status"] == "error" and document["result"] is None
    assert document["exit_code"] == 4 and str(tmp_path / "nowhere") in document["error"]
    assert error.stderr.startswith("ERROR: ")  # the human line stays on stderr
    usage = summary_of(maniwav("export", str(workspace), "--json"))  # no --format
    assert usage["status"] == "error" and usage["exit_code"] == 2
    assert usage["command"] == "export" and "--format" in usage["error"]


def test_ingest_failures_are_printed_once_and_not_counted_as_ingested(
    tmp_path: Path, gopro_dir: Path
):
    src = tmp_path / "src"
    src.mkdir()
    (src / "good.mp4").symlink_to(gopro_dir / "hero7.mp4")
    (src / "bad.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + b"\x00" * 4000)
    proc = maniwav("ingest", str(src), "-o", str(tmp_path / "ws"), "-j", "1")
    assert proc.returncode == 1
    assert proc.stdout.startswith("2 recordings in ") and "1 ingested" in proc.stdout
    failed = [line for line in proc.stderr.splitlines() if "src-bad" in line]
    assert len(failed) == 1 and failed[0].startswith("failed src-bad: "), proc.stderr
    assert "1 recording failed to ingest" in proc.stderr
    again = summary_of(maniwav("ingest", str(src), "-o", str(tmp_path / "ws"), "--json", "-j", "1"))
    assert again["status"] == "failed" and again["exit_code"] == 1
    assert again["result"]["ingested"] == [] and again["result"]["skipped"] == ["src-good"]
    assert [f["recording_id"] for f in again["result"]["failed"]] == ["src-bad"]


def test_export_formats_are_the_librarys():
    import typer.main
    from maniwav_cli.app import _register, app

    from maniwav_data.config.export import CAMERA_CODECS
    from maniwav_data.export import FORMATS

    _register("export")
    export = typer.main.get_command(app).commands["export"]  # type: ignore[attr-defined]
    choices = {p.name: tuple(getattr(p.type, "choices", ())) for p in export.params}
    assert choices["format"] == FORMATS
    assert choices["camera_codec"] == CAMERA_CODECS


def test_episodes_take_repeats_and_commas_in_every_command():
    from maniwav_cli.app import split_list

    assert split_list(["a,b", "c", " d , "]) == ["a", "b", "c", "d"]
    assert split_list([]) is None and split_list(None) is None
    for name in ("augment", "export", "report"):
        # help text is wrapped, at spaces and after hyphens
        text = " ".join(maniwav(name, "--help").stdout.split()).replace("- ", "-")
        assert "-e, --episodes ID[,ID...]" in text and "repeat or comma-separate" in text, name


# -- Ctrl-C ---------------------------------------------------------------------------


def test_ctrl_c_exits_130_and_leaves_nothing_partial(workspace: Path, tmp_path: Path):
    out = tmp_path / "out" / "dataset.zarr.zip"
    out.parent.mkdir()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "maniwav_cli",
            "export",
            str(workspace),
            "-f",
            "umi-zarr",
            "-o",
            str(out),
            "--camera-codec",
            "jpegxl",
            "--jpegxl-effort",
            "9",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 300
    # interrupt while the export is writing (its temporary exists), not before or after
    while not any(out.parent.iterdir()):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines()[-1] == "Interrupted."
    assert "Traceback" not in stderr and stdout == ""
    assert list(out.parent.iterdir()) == []  # no output, no temporary


def test_ctrl_c_stops_the_worker_pool_and_cleans_up(tmp_path: Path, gopro_dir: Path):
    src = tmp_path / "src"
    src.mkdir()
    for i in range(6):  # copies: links to one file are one capture, ingested once
        shutil.copyfile(gopro_dir / "hero7.mp4", src / f"cam{i}.mp4")
        with (src / f"cam{i}.mp4").open("ab") as fh:  # content of its own: a `free` box
            fh.write((9 + i).to_bytes(4, "big") + b"free" + bytes(i + 1))
    ws = tmp_path / "ws"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "maniwav_cli",
            "ingest",
            str(src),
            "-o",
            str(ws),
            "-j",
            "2",
            "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 300
    recordings = ws / "recordings"
    while not (recordings.is_dir() and any(recordings.iterdir())):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)
    workers = _children(proc.pid)
    assert workers  # the pool is running
    proc.send_signal(signal.SIGINT)  # to the parent only, as `kill -INT` does
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines()[-1] == "Interrupted."
    document = summary_of(subprocess.CompletedProcess(proc.args, 130, stdout, stderr))
    assert document["status"] == "interrupted"
    assert not (ws / "manifest.json").exists()
    leftovers = [p.name for p in recordings.iterdir() if p.name.startswith(".")]
    assert leftovers == [], leftovers
    deadline = time.monotonic() + 30
    while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in workers)  # the pool's workers are gone


# A pool whose workers take 2 s to start (a sitecustomize that sleeps, on the workers'
# PYTHONPATH only): Ctrl-C on a terminal reaches them while they import.
_SLOW_START_POOL = """
import os, sys, time
from maniwav_data.execution.executor import LocalExecutor
os.environ["PYTHONPATH"] = os.pathsep.join([sys.argv[1], os.environ.get("PYTHONPATH", "")])
print("pool", flush=True)
try:
    for _ in LocalExecutor(2).map_unordered(time.sleep, [("a", (20,)), ("b", (20,))]):
        pass
except KeyboardInterrupt:
    sys.stderr.write("Interrupted.\\n")
    sys.exit(130)
sys.exit(0)
"""


def test_ctrl_c_while_workers_start_prints_no_worker_traceback(tmp_path: Path):
    slow = tmp_path / "slow"
    slow.mkdir()
    started = tmp_path / "started"
    (slow / "sitecustomize.py").write_text(
        f"import pathlib, time\npathlib.Path({str(started)!r}).touch()\ntime.sleep(2)\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_START_POOL, str(slow)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's job
    )
    deadline = time.monotonic() + 60
    while not started.exists():  # a worker is inside its interpreter's start-up
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)  # as Ctrl-C on a terminal: every process
    t0 = time.monotonic()
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert stderr.strip() == "Interrupted.", stderr  # no worker's KeyboardInterrupt
    # the interrupted workers do not run their tasks (20 s) to the end of the grace time
    assert time.monotonic() - t0 < 8


@pytest.mark.parametrize("delay_s", [3.0, 4.5])
def test_ctrl_c_to_the_demo_prints_only_interrupted(tmp_path: Path, delay_s: float):
    """Ctrl-C (to the process group) during ``maniwav demo``, while its stages start
    their worker pools: one line, exit code 130."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "maniwav_cli", "demo", "-o", str(tmp_path / "d"), "-j", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    time.sleep(delay_s)
    os.killpg(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.skip(f"the demo finished within {delay_s} s")
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines()[-1] == "Interrupted."
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return False
    return state != "Z"


def test_counts_read_as_english():
    from maniwav_cli.output import plural

    assert [plural(n, "copy") for n in (0, 1, 2)] == ["0 copies", "1 copy", "2 copies"]
    assert [plural(n, "error") for n in (0, 1)] == ["0 errors", "1 error"]
    assert plural(1, "episode") == "1 episode" and plural(3, "episode") == "3 episodes"


def test_calibrate_threshold_default_is_the_detectors():
    """The option is built from the detector's config field (maniwav_data.config)."""
    import typer.main
    from maniwav_cli.app import _register, app

    from maniwav_data.calibrate.latency import TapConfig

    _register("calibrate-latency")
    group = typer.main.get_command(app)
    command = group.commands["calibrate-latency"]  # type: ignore[attr-defined]
    option = next(p for p in command.params if p.name == "threshold_db")
    assert option.default == TapConfig.threshold_db == TapConfig().threshold_db
