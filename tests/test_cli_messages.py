"""Messages, help and progress of the command line as a new user meets them (issue 31):
one error style, global options on either side of the command, choices and defaults in
every help, "did you mean" for mistyped values, the next command after ingest and split,
and progress lines when stderr is not a terminal.

Commands run through the real entry point in a subprocess (pipes, no terminal) on a
workspace ingested from the real GoPro fixtures.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from maniwav_data.progress import ProgressEvent
from maniwav_data.store.schema import validate


def maniwav(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "maniwav_cli", *args],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=600,
    )


def _summary(proc: subprocess.CompletedProcess[str]) -> dict:
    (line,) = [line for line in proc.stdout.splitlines() if line.strip()]
    document = json.loads(line)
    validate(document, "cli_summary")
    return document


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory, gopro_dir: Path) -> Path:
    ws = tmp_path_factory.mktemp("messages") / "ws"
    proc = maniwav("ingest", str(gopro_dir), "-o", str(ws))
    assert proc.returncode == 0, proc.stderr
    # the text summary ends with what to run next
    assert proc.stdout.splitlines()[-1] == f"next: maniwav split {ws}"
    assert re.search(r"\(\d+\.\d s\)", proc.stdout), proc.stdout  # seconds, not 0.006 h
    return ws


@pytest.mark.parametrize("where", ["before", "after"])
def test_global_options_go_before_or_after_the_command(workspace: Path, where: str) -> None:
    quiet = (
        ["-q", "split", str(workspace)] if where == "before" else ["split", str(workspace), "-q"]
    )
    proc = maniwav(*quiet)
    assert proc.returncode == 0 and proc.stdout == "" and proc.stderr == "", proc.stderr
    as_json = (
        ["--json", "split", str(workspace)]
        if where == "before"
        else ["split", str(workspace), "--json"]
    )
    document = _summary(maniwav(*as_json))
    assert document["command"] == "split" and document["status"] == "ok"


def test_split_says_what_to_run_next_in_text_mode_only(workspace: Path) -> None:
    text = maniwav("split", str(workspace))
    assert text.returncode == 0
    assert text.stdout.splitlines()[-1].startswith(f"next: maniwav report {workspace}")
    assert "next:" not in maniwav("split", str(workspace), "--json").stdout


def test_every_error_has_one_style_and_json_carries_it_bare(
    workspace: Path, tmp_path: Path
) -> None:
    cases = [
        (["split", str(workspace), "--bogus"], 2, "No such option: --bogus"),
        (["split", str(workspace), "--by", "fil"], 2, "Did you mean 'file'?"),
        (["export", str(workspace)], 2, "Missing option '--format'"),
        (["split", str(tmp_path / "nowhere")], 4, "not a workspace"),
    ]
    for args, code, words in cases:
        proc = maniwav(*args)
        assert proc.returncode == code, (args, proc.stderr)
        [line] = proc.stderr.splitlines()  # one line, no usage block
        assert line.startswith("ERROR: ") and words in line, line
        assert "Error:" not in line and "Usage:" not in proc.stderr
        document = _summary(maniwav(*args, "--json"))
        assert document["exit_code"] == code and words in document["error"]
        assert not document["error"].upper().startswith("ERROR")
    # a usage error says where the options are listed
    assert "(see 'maniwav split -h')" in maniwav("split", "--bogus").stderr


def test_mistyped_values_get_a_suggestion() -> None:
    for args, suggestion in (
        (["split", "--by", "umi-pln"], "'umi-plan'"),
        (["ingest", "x", "--executor", "dsk"], "'dask'"),
        (["augment", "--level", "snrr"], "'snr'"),
        (["export", "-f", "lerobt"], "'lerobot'"),
        (["export", "-f", "parquet", "--mcap-video", "h265"], "'h264'"),
        (["calibrate-latency", "--channel", "contct"], "'contact'"),
        (["calibrate-latency", "--method", "xcor", "--reference", "a", "--target", "b"], "'xcorr'"),
    ):
        proc = maniwav(*args)
        assert proc.returncode == 2, proc.stderr
        assert f"Did you mean {suggestion}?" in proc.stderr, proc.stderr
    # nothing close: the choices, no guess
    far = maniwav("split", "--by", "frames").stderr
    assert "is not one of 'file', 'umi-plan'" in far and "Did you mean" not in far


def _options(help_text: str) -> dict[str, str]:
    """``{"--by": "<file|...> Where boundaries come from ..."}`` from a --help page."""
    body = help_text.split("Options:", 1)[1].split("Examples:", 1)[0]
    out: dict[str, str] = {}
    current = None
    for line in body.splitlines():
        m = re.match(r"\s{2}(-\w, )?(--[\w-]+)(.*)", line)
        if m:
            current = m.group(2)
            out[current] = m.group(3)
        elif current:
            out[current] += " " + line.strip()
    return {k: " ".join(v.split()) for k, v in out.items()}


COMMANDS = ("ingest", "demo", "calibrate-latency", "split", "augment", "build-noise-bank",
            "export", "report", "detect-tags")  # fmt: skip


def test_help_lists_choices_and_every_default() -> None:
    helps = {name: _options(maniwav(name, "--help").stdout) for name in COMMANDS}
    assert helps["split"]["--by"].startswith("<file|umi-plan|hilight|imu-still|csv>")
    assert helps["augment"]["--level"].startswith("<same-scale|snr>")
    assert helps["export"]["--mcap-video"].startswith("<jpeg|h264>")
    assert helps["calibrate-latency"]["--channel"].startswith("<auto|contact|environment|N>")
    assert helps["calibrate-latency"]["--method"].startswith("<gcc-phat|xcorr>")
    for name in ("ingest", "report", "export", "calibrate-latency", "detect-tags"):
        assert helps[name]["--executor"].startswith("<local|dask>"), name
    for name, options in helps.items():
        for option, text in options.items():
            takes_value = re.match(r"(<[^>]+>|[A-Z][A-Z\[\],.]*) ", text)
            if option in ("--help", "--quiet", "--json", "--debug") or not takes_value:
                continue  # flags are off unless given
            assert "Default" in text or "[required]" in text, (name, option, text)
            assert "<str>" not in text or option not in ("--by", "--executor", "--level"), text
    for option in (
        "--image-size",
        "--samples-per-block",
        "--camera-jpeg-quality",
        "--jpegxl-effort",
    ):
        assert "Default: " in helps["export"][option], option
    # -j says what its default does in each command
    assert "Default: 0 = one process" in helps["export"]["--workers"]
    assert "Default: 0 = one per core" in helps["ingest"]["--workers"]


def test_the_cli_choices_are_the_librarys() -> None:
    from typing import get_args

    from maniwav_data.config.augment import ChannelMode, ClipMode, LevelMode
    from maniwav_data.execution.executor import EXECUTOR_KINDS
    from maniwav_data.store.episodes import SPLIT_SOURCES

    helps = {name: _options(maniwav(name, "--help").stdout) for name in ("split", "augment")}
    listed = lambda text: tuple(text[1 : text.index(">")].split("|"))  # noqa: E731
    assert listed(helps["split"]["--by"]) == SPLIT_SOURCES
    assert listed(helps["augment"]["--level"]) == get_args(LevelMode)
    assert listed(helps["augment"]["--clip"]) == get_args(ClipMode)
    assert listed(helps["augment"]["--noise-channels"]) == get_args(ChannelMode)
    assert listed(helps["augment"]["--executor"]) == EXECUTOR_KINDS
    from maniwav_data.config.calibrate import CHANNELS, METHODS

    calibrate = _options(maniwav("calibrate-latency", "--help").stdout)
    assert listed(calibrate["--method"]) == METHODS
    assert listed(calibrate["--channel"]) == ("auto", *CHANNELS, "N")


def test_calibrate_channel_takes_a_name_in_any_case_or_a_number(tmp_path: Path) -> None:
    """The names are checked while parsing; a number or a capitalised name gets past the
    parser to the command (which then finds no workspace); a negative number does not."""
    missing = str(tmp_path / "nothing")
    for value in ("1", "Environment", "auto"):
        proc = maniwav("calibrate-latency", missing, "--channel", value)
        assert "no such recording or workspace" in proc.stderr, (value, proc.stderr)
        assert "--channel" not in proc.stderr, (value, proc.stderr)
    bad = maniwav("calibrate-latency", missing, "--channel", "-1")
    assert bad.returncode == 2
    assert "is not one of 'auto', 'contact', 'environment' or a channel number" in bad.stderr


# -- progress ------------------------------------------------------------------------


def test_progress_lines_give_done_rate_and_time_left() -> None:
    from maniwav_cli.progress import ProgressLines

    now = [100.0]
    lines: list[str] = []
    progress = ProgressLines("report", interval_s=5.0, write=lines.append, clock=lambda: now[0])
    for done in range(0, 41):
        now[0] = 100.0 + 0.5 * done  # 2 items/s
        progress(ProgressEvent("report", done, 40))
    progress.finish()
    # one line every 5 s of the 20 s run, and one at the end
    assert len(lines) == 4, lines
    assert lines[0] == "report: 10/40 items (25 %), 2 items/s, 0:15 left, 0:05 elapsed"
    assert lines[-1] == "report: 40/40 items (100 %), 2 items/s, done in 0:20"
    # a short run prints nothing
    quick: list[str] = []
    short = ProgressLines("ingest", interval_s=5.0, write=quick.append, clock=lambda: now[0])
    for done in range(3):
        short(ProgressEvent("ingest", done, 2))
    short.finish()
    assert quick == []
    # one slow item: its end is said
    slow: list[str] = []
    one = ProgressLines("export", interval_s=5.0, write=slow.append, clock=lambda: now[0])
    now[0] = 0.0
    one(ProgressEvent("export", 0, 1))
    now[0] = 65.0
    one(ProgressEvent("export", 1, 1))
    one.finish()
    assert slow == ["export: 1/1 items (100 %), 0.92 items/min, done in 1:05"]


def test_progress_lines_off_a_terminal(workspace: Path, tmp_path: Path) -> None:
    proc = maniwav(
        "report", str(workspace), "-o", str(tmp_path / "r"), "-f", "json", "--json",
        env={"MANIWAV_PROGRESS_S": "0"},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("report: ")]
    assert lines, proc.stderr
    assert re.fullmatch(r"report: 4/4 items \(100 %\), [\d.]+ items/s, done in \d+:\d\d", lines[-1])
    assert any(" left, " in line for line in lines), lines
    _summary(proc)  # stdout still holds the JSON object alone
    # on a pipe with -q: nothing
    quiet = maniwav("report", str(workspace), "-o", str(tmp_path / "q"), "-f", "json", "-q",
                    env={"MANIWAV_PROGRESS_S": "0"})  # fmt: skip
    assert quiet.returncode == 0 and quiet.stderr == ""


def test_the_bar_on_a_terminal_shows_the_time_left(workspace: Path, tmp_path: Path) -> None:
    from test_cli import _on_a_terminal

    out = tmp_path / "r"
    drawn = _on_a_terminal(
        ["report", str(workspace), "-o", str(out), "-f", "json"], {"TERM": "xterm-256color"}
    )
    # rich's bar: items done, elapsed, then "eta" and the time left (-:--:-- until known)
    assert re.search(r"report.*\d+/\d+.*\d:\d\d:\d\d.*eta.*(\d|-):[\d-]{2}:[\d-]{2}", drawn), drawn
    assert "items/s" not in drawn  # no plain lines on a terminal


def test_a_mistyped_episode_id_gets_a_suggestion(workspace: Path) -> None:
    assert maniwav("split", str(workspace), "-q").returncode == 0
    proc = maniwav("report", str(workspace), "-f", "json", "-e", "gopro-hero7-e00", "-q")
    assert proc.returncode == 4
    [line] = proc.stderr.splitlines()
    assert line.startswith("ERROR: ") and "did you mean 'gopro-hero7-e000'" in line, line


def test_negative_numbers_are_values_not_options(workspace: Path, tmp_path: Path) -> None:
    """``--latency -5`` is the value -5 s, not an unknown option ``-5`` (no ``=`` needed),
    wherever the option stands."""
    out = tmp_path / "neg"
    assert maniwav("split", str(workspace)).returncode == 0  # (again) the episodes to export
    proc = maniwav("export", str(workspace), "-f", "parquet", "-o", str(out), "--latency", "-0.005")
    assert proc.returncode == 0, proc.stderr
    assert "offset -0.0050 s (given)" in proc.stdout, proc.stdout
    missing = str(tmp_path / "nothing")
    for args in (
        ["export", missing, "--latency", "-5", "-f", "parquet"],
        ["export", "-f", "parquet", "--latency", "-5", missing],
        ["calibrate-latency", missing, "--image-latency", "-0.1"],
        ["calibrate-latency", "--image-latency", "-.1", missing, "--channel", "0"],
    ):
        proc = maniwav(*args)
        assert "No such option" not in proc.stderr, (args, proc.stderr)
        assert missing in proc.stderr, (args, proc.stderr)
