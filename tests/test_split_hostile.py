"""Hostile split inputs: plans and pickles that are malformed or built to blow up.

Each is a one-line InputError naming the file; the ones built to exhaust memory or time
are loaded in a memory-capped subprocess.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from _bounded import run_python

from maniwav_data.errors import InputError, UnsafePickleError
from maniwav_data.split.safe_pickle import MAX_DEPTH, load_pickle
from maniwav_data.split.umi_plan import propose_from_plan
from maniwav_data.store.location import Location


def _laughs(levels: int = 20, fanout: int = 10) -> bytes:
    """A protocol-2 pickle of ``levels`` nested lists, each ``fanout`` references to the
    one below it: a few hundred bytes that stand for ``fanout ** levels`` values."""
    out = bytearray(b"\x80\x02K\x00")  # PROTO 2, the int 0
    for level in range(levels):
        out += b"q" + bytes([level % 256])  # BINPUT: memoize the value below
        out += b"("  # MARK
        out += (b"h" + bytes([level % 256])) * fanout  # BINGET x fanout
        out += b"l"  # LIST
    out += b"."
    return bytes(out)


def test_billion_laughs_pickle_is_refused_in_bounded_memory_and_time(tmp_path: Path):
    path = tmp_path / "dataset_plan.pkl"
    path.write_bytes(_laughs())
    assert len(path.read_bytes()) < 600
    result = run_python(
        "import sys\n"
        "from maniwav_data.split.safe_pickle import load_pickle\n"
        "from maniwav_data.errors import InputError\n"
        f"try:\n    load_pickle({str(path)!r})\n"
        "except InputError as err:\n    print(err.one_line()); sys.exit(2)\n",
        timeout_s=60,
    )
    assert result.returncode == 2, result.stderr
    assert result.stdout.strip().startswith(f"{path}: pickle expands to more than")


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"\x80\x02c__builtin__\nbytearray\nJ\x00\x00\x00\x7f\x85R.", "bytearray of 2130706432"),
        (b"\x80\x02c__builtin__\nrange\n\x8a\x06\x00\x00\x00\x00\x00\x01\x85R.", "range of"),
    ],
)
def test_pickle_calls_asking_for_huge_allocations_are_refused(
    tmp_path: Path, payload: bytes, reason: str
):
    path = tmp_path / "p.pkl"
    path.write_bytes(payload)
    with pytest.raises(UnsafePickleError, match=reason) as err:
        load_pickle(path)
    assert err.value.path == str(path)


def test_deeply_nested_pickle_is_refused(tmp_path: Path):
    value: Any = 0
    for _ in range(MAX_DEPTH + 5):
        value = [value]
    path = tmp_path / "deep.pkl"
    path.write_bytes(pickle.dumps(value))
    with pytest.raises(InputError, match=f"nested deeper than {MAX_DEPTH} levels"):
        load_pickle(path)
    # a pickle far too deep for Python's recursion is refused as well, not a crash
    deep = b"\x80\x02" + b"](" * 200_000 + b"e" * 200_000 + b"."
    path.write_bytes(deep)
    with pytest.raises(InputError, match=r"nested deeper|not a readable|too large or deep"):
        load_pickle(path)


def _episode(**over: Any) -> dict[str, Any]:
    n = 5
    ep = {
        "episode_timestamps": np.arange(n) / 60.0,
        "grippers": [
            {
                "tcp_pose": np.zeros((n, 6)),
                "gripper_width": np.full(n, 0.05),
                "demo_start_pose": np.zeros(6),
                "demo_end_pose": np.zeros(6),
            }
        ],
        "cameras": [{"video_path": "demo_a/raw_video.mp4", "video_start_end": (10, 10 + n)}],
    }
    ep.update(over)
    return ep


def _plan(tmp_path: Path, plan: Any) -> tuple[Path, Path, dict]:
    demos = tmp_path / "demos"
    (demos / "demo_a").mkdir(parents=True, exist_ok=True)
    path = tmp_path / "dataset_plan.pkl"
    path.write_bytes(pickle.dumps(plan))
    video = (demos / "demo_a" / "raw_video.mp4").resolve()
    return path, demos, {Location(video): SimpleNamespace(recording_id="s-demo_a")}


def test_a_well_formed_plan_gives_its_episode(tmp_path: Path):
    path, demos, by_video = _plan(tmp_path, [_episode()])
    (got,) = propose_from_plan(path, demos, by_video).candidates
    assert (got.recording_id, got.start_frame, got.stop_frame) == ("s-demo_a", 10, 15)


BAD_POSE = np.zeros((5, 6))
BAD_POSE[2, 3] = np.nan
NAN_WIDTH = np.full(5, 0.05)
NAN_WIDTH[4] = np.nan


@pytest.mark.parametrize(
    ("plan", "reason"),
    [
        ([{"grippers": [], "cameras": []}], "plan episode 0 lacks episode_timestamps"),
        ([_episode(cameras=7)], "plan episode 0 is malformed (TypeError"),
        ([_episode(grippers=[{"tcp_pose": "x"}])], "plan episode 0 tcp_pose is not numeric"),
        ([_episode(episode_timestamps={"a": 1})], "plan episode 0 is malformed"),
        ([_episode(episode_timestamps=[0.0, float("inf")])], "non-finite values"),
        (
            [_episode(cameras=[{"video_path": "demo_a", "video_start_end": (0, float("inf"))}])],
            "plan episode 0 is malformed (OverflowError",
        ),
        (
            [_episode(cameras=[{"video_path": "de\0mo", "video_start_end": (0, 5)}])],
            "video_path holds a null byte",
        ),
        ([_episode(grippers=[{**_episode()["grippers"][0], "tcp_pose": BAD_POSE}])], "tcp_pose"),
        (
            [_episode(grippers=[{**_episode()["grippers"][0], "demo_end_pose": [np.inf] * 6}])],
            "demo_end_pose has non-finite values",
        ),
        (
            [_episode(grippers=[{**_episode()["grippers"][0], "gripper_width": [np.nan] * 5}])],
            "plan episode 0 gripper_width has non-finite values",
        ),
        (
            [_episode(grippers=[{**_episode()["grippers"][0], "gripper_width": NAN_WIDTH}])],
            "plan episode 0 gripper_width has non-finite values",
        ),
        ({"not": "a list"}, "a dataset plan must be a list of episode dicts"),
    ],
)
def test_malformed_plans_are_one_line_errors_naming_the_plan(
    tmp_path: Path, plan: Any, reason: str
):
    path, demos, by_video = _plan(tmp_path, plan)
    with pytest.raises(InputError) as err:
        propose_from_plan(path, demos, by_video)
    assert reason in err.value.message
    assert err.value.path == str(path)
    assert "\n" not in err.value.one_line()


def test_nan_poses_in_tracked_trajectory_frames_are_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    from maniwav_data.split import umi_plan
    from maniwav_data.split.umi_plan import propose_from_trajectory

    header = "frame_idx,timestamp,state,is_lost,is_keyframe,x,y,z,q_x,q_y,q_z,q_w\n"
    rows = [f"{i},{i / 60},2,False,False,0.1,0.2,0.3,0,0,0,1\n" for i in range(40)]
    rows[7] = "7,0.1166,2,False,False,nan,0.2,0.3,0,0,0,1\n"
    rows[30] = "30,0.5,2,True,False,nan,nan,nan,nan,nan,nan,nan\n"  # lost: may be anything
    (tmp_path / "camera_trajectory.csv").write_text(header + "".join(rows))
    rec = SimpleNamespace(recording_id="s-demo")
    with pytest.raises(InputError) as err:
        propose_from_trajectory(rec, tmp_path, None)  # type: ignore[arg-type]
    assert err.value.path == str(tmp_path / "camera_trajectory.csv")
    assert err.value.message == (
        "camera trajectory has non-finite poses in 1 tracked frames (first: frame_idx 7)"
    )
    rows[7] = "7,0.1166,2,False,False,0.1,0.2,0.3,0,0,0,1\n"
    (tmp_path / "camera_trajectory.csv").write_text(header + "".join(rows))
    # no finger tags here: the demo has no widths (NaN), which is not what this tests
    monkeypatch.setattr(
        umi_plan, "_widths", lambda rec, demo_dir, frames, ws: (frames * np.nan, {}, "")
    )
    got = propose_from_trajectory(rec, tmp_path, None)  # type: ignore[arg-type]
    assert [(c.start_frame, c.stop_frame) for c in got.candidates] == [(0, 30), (31, 40)]


def _global(module: str, name: str) -> bytes:
    return b"c" + module.encode() + b"\n" + name.encode() + b"\n"


def _int(n: int) -> bytes:
    return b"J" + n.to_bytes(4, "little", signed=True)  # BININT


def _text(s: str) -> bytes:
    return b"X" + len(s).to_bytes(4, "little") + s.encode()  # BINUNICODE


_DTYPE_O8 = _global("numpy", "dtype") + _text("O8") + b"\x85R"  # dtype("O8")
_HUGE = 300_000_000  # an object array of these: 2.4 GB of pointers
_GIB_1 = (1 << 30) - 1  # just under the per-call bytearray limit


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        # numpy.ndarray((3e8,), dtype("O8")): 98 bytes that allocated 2.4 GB before refusal
        (
            b"\x80\x02"
            + _global("numpy", "ndarray")
            + _int(_HUGE)
            + b"\x85"
            + _DTYPE_O8
            + b"\x86R.",
            "(ndarray asks for 2400000000), over the",
        ),
        # the same through numpy's own reconstructor, as numpy's pickles call it
        (
            b"\x80\x02"
            + _global("numpy.core.multiarray", "_reconstruct")
            + _global("numpy", "ndarray")
            + _int(_HUGE)
            + b"\x85"
            + _DTYPE_O8
            + b"\x87R.",
            "(_reconstruct asks for 2400000000), over the",
        ),
        # ... and through NEWOBJ: ndarray.__new__(ndarray, (3e8,), dtype)
        (
            b"\x80\x02"
            + _global("numpy", "ndarray")
            + _int(_HUGE)
            + b"\x85"
            + _DTYPE_O8
            + b"\x86\x81.",
            "(ndarray asks for 2400000000), over the",
        ),
        # twenty bytearray calls each under the per-call limit: 20 GiB together
        (
            b"\x80\x02("
            + (_global("builtins", "bytearray") + _int(_GIB_1) + b"\x85R") * 20
            + b"l.",
            "(bytearray asks for 1073741887), over the",
        ),
        # list(range(5e7)): a range is lazy, the list of its ints is 2 GB
        (
            b"\x80\x02"
            + _global("builtins", "list")
            + _global("builtins", "range")
            + _int(50_000_000)
            + b"\x85R\x85R.",
            "(list asks for 2000000064)",
        ),
    ],
    ids=["ndarray", "reconstruct", "newobj", "twenty-bytearrays", "list-of-range"],
)
def test_pickle_calls_are_bounded_in_total_before_they_allocate(
    tmp_path: Path, payload: bytes, reason: str
):
    path = tmp_path / "dataset_plan.pkl"
    path.write_bytes(payload)
    assert len(payload) < 800
    # in a 1 GB process: an allocation made before the refusal would be a MemoryError
    result = run_python(
        "import sys\n"
        "from maniwav_data.split.safe_pickle import load_pickle\n"
        "from maniwav_data.errors import UnsafePickleError\n"
        f"try:\n    load_pickle({str(path)!r})\n"
        "except UnsafePickleError as err:\n"
        "    print(err.one_line())\n"
        # VmHWM, not ru_maxrss: Linux keeps the latter across the exec from pytest's fork
        "    print(next(int(x.split()[1]) for x in open('/proc/self/status')"
        " if x.startswith('VmHWM')))\n"
        "    sys.exit(2)\n",
        timeout_s=60,
    )
    assert result.returncode == 2, result.stdout + result.stderr
    line, peak_kib = result.stdout.strip().splitlines()
    assert line.startswith(f"{path}: ") and reason in line, line
    assert int(peak_kib) < 300_000  # nothing near the asked-for size was allocated


@pytest.mark.parametrize(
    ("state", "reason"),
    [
        # an object array of 3 elements set from 1 value: numpy reads past the list (crash)
        (b"K\x01K\x03\x85" + _DTYPE_O8 + b"\x89]K\x01at", "object array of 3 elements from 1"),
        (
            b"K\x01K\x03\x85"
            + _global("numpy", "dtype")
            + _text("f8")
            + b"\x85R\x89C\x08"
            + b"\0" * 8
            + b"t",
            "array of 24 bytes from 8 bytes",
        ),
    ],
    ids=["object-short-list", "bytes-short"],
)
def test_array_states_that_do_not_fill_their_shape_are_refused(
    tmp_path: Path, state: bytes, reason: str
):
    # _reconstruct(ndarray, (0,), b"b") then BUILD with (1, shape, dtype, False, data)
    head = (
        b"\x80\x02"
        + _global("numpy.core.multiarray", "_reconstruct")
        + _global("numpy", "ndarray")
        + b"K\x00\x85C\x01b\x87R"
    )
    path = tmp_path / "dataset_plan.pkl"
    path.write_bytes(head + b"(" + state + b"b.")
    result = run_python(
        "import sys\n"
        "from maniwav_data.split.safe_pickle import load_pickle\n"
        "from maniwav_data.errors import UnsafePickleError\n"
        f"try:\n    load_pickle({str(path)!r})\n"
        "except UnsafePickleError as err:\n    print(err.one_line()); sys.exit(2)\n",
        timeout_s=60,
    )
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert reason in result.stdout, result.stdout
