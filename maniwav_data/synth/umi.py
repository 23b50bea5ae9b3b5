"""UMI / ManiWAV session folders, dataset plans, and a hostile pickle.

Raw layout (what a user copies off the cameras)::

    <root>/raw_videos/mapping.mp4                       the mapping video (longest)
    <root>/raw_videos/gripper_calibration/GX010002.MP4
    <root>/raw_videos/GX010003.MP4, GX010004.MP4, ...   demos
    <root>/dataset_plan.pkl                             (with_plan)

``processed=True`` then does what UMI's pipeline does: each video is *moved* to
``demos/<name>/raw_video.mp4`` and replaced by a relative symlink, where ``<name>`` is
``mapping``, ``gripper_calibration_<serial>_<start>`` or ``demo_<serial>_<start>`` with
``<start>`` = UMI's start time formatted ``%Y.%m.%d_%H.%M.%S.%f``; demo folders get
``imu_data.json`` (gopro-telemetry layout), ``camera_trajectory.csv`` (ORB-SLAM3 layout) and
``tag_detection.pkl``; the gripper calibration folder gets ``gripper_range.json``.

UMI's start time of a video (``mp4_get_start_datetime``): the *date* of the video stream's
``creation_time`` plus the timecode read as non-drop frames at the rounded rate and divided
by the real rate, ``((3600 h + 60 m + s) * 60 + f) / (60000/1001)`` s. This module names
folders with exactly that value (reading a drop-frame ``;`` label the same way).

Plan ``episode_timestamps`` are POSIX seconds of that start time read as UTC plus
``frame / fps`` (UMI reads it in the local time zone; equal when ``TZ=UTC``).

Pickles are written as UMI's environment (numpy 1.x) writes them: numpy arrays reference
``numpy.core.multiarray._reconstruct`` (protocol 3). The plan's trajectories are smooth
known functions; ``tcp_pose`` is the SLAM camera pose moved :data:`TCP_OFFSET_M` along the
camera's z axis, as a rotation vector pose ``(x, y, z, rx, ry, rz)``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import pickle
import shlex
import shutil
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from maniwav_data.errors import ConfigError
from maniwav_data.synth.recording import gopro_name, write_recording
from maniwav_data.synth.spec import RecordingSpec, RecordingTruth, advance_timecode

TCP_OFFSET_M = 0.13
GAP_BETWEEN_RECORDINGS_S = 7.0
PLAN_START_FRAME = 3
PLAN_END_MARGIN_FRAMES = 5
SLAM_LOST_FRAMES = 2


@dataclass(frozen=True, eq=False)
class UmiSessionTruth:
    """What :func:`write_umi_session` wrote. Truth paths are where the videos finally are
    (``demos/.../raw_video.mp4`` when processed). ``demo_dirs`` are the demos' folder names
    under ``demos/`` (also when not processed: the names UMI's pipeline will give them, which
    the plan's ``video_path`` entries use)."""

    root: Path
    demos: list[RecordingTruth]
    mapping: RecordingTruth
    gripper_calibration: RecordingTruth
    plan_episodes: list[dict[str, Any]] | None
    demo_dirs: list[str]


def umi_start_datetime(spec: RecordingSpec) -> datetime:
    """UMI's start time of a recording (naive, as UMI computes it; see module docstring)."""
    if spec.timecode is None or spec.creation_time is None:
        raise ConfigError("UMI naming needs a timecode and a creation_time")
    h, m, s = (int(x) for x in spec.timecode[:8].split(":"))
    f = int(spec.timecode[9:])
    frames = (3600 * h + 60 * m + s) * round(spec.frame_rate) + f
    seconds = float(frames / Fraction(spec.frame_rate))
    day = spec.creation_time.replace(hour=0, minute=0, second=0, microsecond=0, tzinfo=None)
    return day + timedelta(seconds=seconds)


def _folder_stamp(spec: RecordingSpec) -> str:
    return umi_start_datetime(spec).strftime(r"%Y.%m.%d_%H.%M.%S.%f")


def _advance(spec: RecordingSpec, seconds: float) -> dict[str, Any]:
    """Timecode and creation_time of a recording started ``seconds`` after ``spec``."""
    frames = round(seconds * spec.frame_rate)
    out: dict[str, Any] = {}
    if spec.timecode is not None:
        out["timecode"] = advance_timecode(spec.timecode, frames, spec.frame_rate)
    if spec.creation_time is not None:
        out["creation_time"] = spec.creation_time + timedelta(seconds=seconds)
    return out


def _dump_pickle(obj: Any, path: Path) -> None:
    """Pickle as numpy 1.x writes array globals (``numpy.core``), protocol 3."""
    data = pickle.dumps(obj, protocol=3)
    data = data.replace(b"cnumpy._core.multiarray\n", b"cnumpy.core.multiarray\n")
    data = data.replace(b"cnumpy._core.numeric\n", b"cnumpy.core.numeric\n")
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_bytes(data)
    tmp.replace(path)


def _rotvec_to_quat(rv: np.ndarray) -> np.ndarray:
    """(n, 3) rotation vectors to (n, 4) quaternions ``(x, y, z, w)``."""
    angle = np.linalg.norm(rv, axis=1, keepdims=True)
    half = 0.5 * angle
    scale = np.where(angle > 1e-12, np.sin(half) / np.maximum(angle, 1e-12), 0.5)
    return np.concatenate([rv * scale, np.cos(half)], axis=1)


def _rotvec_to_matrix(rv: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(rv, axis=1)
    axis = rv / np.maximum(angle, 1e-12)[:, None]
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    c, s = np.cos(angle), np.sin(angle)
    cc = 1 - c
    return np.stack(
        [
            np.stack([c + x * x * cc, x * y * cc - z * s, x * z * cc + y * s], axis=1),
            np.stack([y * x * cc + z * s, c + y * y * cc, y * z * cc - x * s], axis=1),
            np.stack([z * x * cc - y * s, z * y * cc + x * s, c + z * z * cc], axis=1),
        ],
        axis=1,
    )


def camera_trajectory(t: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Smooth SLAM camera trajectory: positions (n, 3) m and rotation vectors (n, 3) rad."""
    rng = np.random.default_rng([seed, 61])
    ph = rng.uniform(0, 2 * np.pi, size=6)
    t = np.asarray(t, dtype=np.float64)
    pos = np.stack(
        [
            0.10 * np.sin(0.5 * t + ph[0]),
            0.05 * np.sin(0.8 * t + ph[1]),
            0.30 + 0.05 * np.cos(0.6 * t + ph[2]),
        ],
        axis=1,
    )
    rv = np.stack(
        [
            0.10 * np.sin(0.4 * t + ph[3]),
            0.15 * np.sin(0.3 * t + ph[4]),
            0.05 * np.sin(0.7 * t + ph[5]),
        ],
        axis=1,
    )
    return pos, rv


def gripper_width(t: np.ndarray, seed: int) -> np.ndarray:
    """Smooth gripper width (n,) in metres, within [0.01, 0.08]."""
    rng = np.random.default_rng([seed, 62])
    ph = float(rng.uniform(0, 2 * np.pi))
    return 0.045 + 0.035 * np.sin(2 * np.pi * np.asarray(t, dtype=np.float64) / 3.0 + ph)


def _tcp_pose(t: np.ndarray, seed: int) -> np.ndarray:
    pos, rv = camera_trajectory(t, seed)
    offset = _rotvec_to_matrix(rv) @ np.array([0.0, 0.0, TCP_OFFSET_M])
    return np.concatenate([pos + offset, rv], axis=1)


def _write_camera_trajectory(path: Path, truth: RecordingTruth) -> None:
    t = truth.frame_time_s
    pos, rv = camera_trajectory(t, truth.spec.seed)
    quat = _rotvec_to_quat(rv)
    tmp = path.with_name(f".{path.name}.partial")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "frame_idx",
                "timestamp",
                "state",
                "is_lost",
                "is_keyframe",
                "x",
                "y",
                "z",
                "q_x",
                "q_y",
                "q_z",
                "q_w",
            ]
        )
        for i in range(len(t)):
            lost = i < SLAM_LOST_FRAMES
            p = np.zeros(3) if lost else pos[i]
            q = np.zeros(4) if lost else quat[i]
            w.writerow(
                [
                    i,
                    f"{t[i]:.6f}",
                    1 if lost else 2,
                    "true" if lost else "false",
                    "true" if (not lost and i % 10 == 0) else "false",
                    *(f"{v:.9f}" for v in p),
                    *(f"{v:.9f}" for v in q),
                ]
            )
    tmp.replace(path)


def _write_imu_json(path: Path, truth: RecordingTruth) -> None:
    """``imu_data.json`` as gopro-telemetry (UMI's extractor) writes it; ``cts`` in ms since
    the first IMU sample, values in the stored axis order."""
    spec = truth.spec
    t0 = truth.imu_time_s[0] if len(truth.imu_time_s) else 0.0
    start = spec.creation_time or datetime(1970, 1, 1)

    def samples(values: np.ndarray) -> list[dict[str, Any]]:
        out = []
        for t, v in zip(truth.imu_time_s, values, strict=True):
            date = start + timedelta(seconds=float(t))
            out.append(
                {
                    "value": [float(x) for x in v],
                    "cts": float((t - t0) * 1000.0),
                    "date": date.strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z",
                    "temperature [°C]": 42.5,
                }
            )
        return out

    doc = {
        "1": {
            "device name": spec.camera_model,
            "streams": {
                "ACCL": {"samples": samples(truth.accl), "name": "Accelerometer", "units": "m/s2"},
                "GYRO": {"samples": samples(truth.gyro), "name": "Gyroscope", "units": "rad/s"},
            },
        },
        "frames/second": float(spec.frame_rate),
    }
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(json.dumps(doc))
    tmp.replace(path)


def _write_tag_detection(path: Path, truth: RecordingTruth) -> None:
    """Per frame ``{frame_idx, time, tag_dict: {0: left, 1: right}}`` with finger tags
    whose x separation follows :func:`gripper_width`."""
    widths = gripper_width(truth.frame_time_s, truth.spec.seed)
    out = []
    for i, (t, wd) in enumerate(zip(truth.frame_time_s, widths, strict=True)):
        tags = {}
        for tag_id, sign in ((0, -1.0), (1, 1.0)):
            x = sign * (wd / 2 + 0.012)
            tvec = np.array([x, 0.045, 0.072])
            cx = truth.spec.width / 2 + x / 0.072 * truth.spec.width * 0.35
            cy = truth.spec.height * 0.85
            r = truth.spec.height * 0.04
            corners = np.array(
                [[cx - r, cy - r], [cx + r, cy - r], [cx + r, cy + r], [cx - r, cy + r]], np.float32
            )
            tags[tag_id] = {"rvec": np.zeros(3), "tvec": tvec, "corners": corners}
        out.append({"frame_idx": i, "time": float(t), "tag_dict": tags})
    _dump_pickle(out, path)


def _move_like_umi(session: Path, video: Path, out_dir: Path) -> Path:
    """UMI 00_process_videos: move to ``out_dir/raw_video.mp4``, symlink back relatively."""
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / "raw_video.mp4"
    shutil.move(str(video), str(target))
    dots = Path(*[".."] * len(video.parent.relative_to(session).parts))
    video.symlink_to(dots / target.relative_to(session))
    return target


def write_umi_session(
    root: Path,
    n_demos: int = 2,
    spec: RecordingSpec = RecordingSpec(),
    with_plan: bool = True,
    processed: bool = False,
) -> UmiSessionTruth:
    """Write a UMI session folder (see module docstring).

    ``spec`` is the demo template: demo ``k`` uses ``seed = spec.seed + 1 + k`` and starts
    :data:`GAP_BETWEEN_RECORDINGS_S` after the previous recording ends (timecode and
    creation_time advance). The mapping video (no taps, ``duration_s + 2`` s) is recorded
    first, then the gripper calibration, then the demos.
    """
    if n_demos < 0:
        raise ConfigError(f"n_demos must be >= 0, got {n_demos}")
    root = Path(root)
    raw = root / "raw_videos"
    mapping_spec, cal_spec, *demo_specs = _session_specs(spec, n_demos)
    mapping = write_recording(raw / "mapping.mp4", mapping_spec)
    cal = write_recording(raw / "gripper_calibration" / gopro_name(1, 2), cal_spec)
    demos = [write_recording(raw / gopro_name(1, 3 + k), s) for k, s in enumerate(demo_specs)]
    demo_dirs = [f"demo_{s.camera_serial}_{_folder_stamp(s)}" for s in demo_specs]
    if processed:
        mapping, cal, demos = _process_like_umi(root, mapping, cal, demos, demo_dirs)
    plan = None
    if with_plan:
        plan = [
            _plan_episode(d, truth, s)
            for d, truth, s in zip(demo_dirs, demos, demo_specs, strict=True)
        ]
        root.mkdir(parents=True, exist_ok=True)
        _dump_pickle(plan, root / "dataset_plan.pkl")
    return UmiSessionTruth(
        root=root,
        demos=demos,
        mapping=mapping,
        gripper_calibration=cal,
        plan_episodes=plan,
        demo_dirs=demo_dirs,
    )


def _session_specs(spec: RecordingSpec, n_demos: int) -> list[RecordingSpec]:
    """Specs of the mapping video, the gripper calibration and the demos, in recording order,
    each starting :data:`GAP_BETWEEN_RECORDINGS_S` after the previous one ends."""
    changes: list[dict[str, Any]] = [
        {"duration_s": spec.duration_s + 2.0, "taps": (), "seed": spec.seed + 1000},
        {"taps": (), "seed": spec.seed + 2000},
        *({"seed": spec.seed + 1 + k} for k in range(n_demos)),
    ]
    elapsed = 0.0
    specs = []
    for change in changes:
        s = dataclasses.replace(spec, **_advance(spec, elapsed), **change)
        elapsed += s.duration_s + GAP_BETWEEN_RECORDINGS_S
        specs.append(s)
    return specs


def _process_like_umi(
    root: Path,
    mapping: RecordingTruth,
    cal: RecordingTruth,
    demos: list[RecordingTruth],
    demo_dirs: list[str],
) -> tuple[RecordingTruth, RecordingTruth, list[RecordingTruth]]:
    """What UMI's pipeline leaves: videos moved into ``demos/<name>/`` and symlinked back,
    with the IMU, trajectory, tag and gripper-range files of each folder. Returns the truths
    with their new paths."""
    demos_root = root / "demos"
    mapping = dataclasses.replace(
        mapping, path=_move_like_umi(root, mapping.path, demos_root / "mapping")
    )
    cal_dir = demos_root / f"gripper_calibration_{cal.spec.camera_serial}_{_folder_stamp(cal.spec)}"
    cal = dataclasses.replace(cal, path=_move_like_umi(root, cal.path, cal_dir))
    demos = [
        dataclasses.replace(truth, path=_move_like_umi(root, truth.path, demos_root / d))
        for d, truth in zip(demo_dirs, demos, strict=True)
    ]
    for truth in [mapping, cal, *demos]:
        _write_imu_json(truth.path.parent / "imu_data.json", truth)
    _write_camera_trajectory(demos_root / "mapping" / "mapping_camera_trajectory.csv", mapping)
    for truth in [cal, *demos]:
        _write_tag_detection(truth.path.parent / "tag_detection.pkl", truth)
    for truth in demos:
        _write_camera_trajectory(truth.path.parent / "camera_trajectory.csv", truth)
    rng_json = {
        "gripper_id": 0,
        "left_finger_tag_id": 0,
        "right_finger_tag_id": 1,
        "max_width": 0.08,
        "min_width": 0.01,
    }
    (cal_dir / "gripper_range.json").write_text(json.dumps(rng_json, indent=2) + "\n")
    return mapping, cal, demos


def _plan_episode(demo_dir: str, truth: RecordingTruth, spec: RecordingSpec) -> dict[str, Any]:
    """One ``dataset_plan.pkl`` episode of a demo: its frames but the first and last few."""
    start, end = PLAN_START_FRAME, truth.n_frames - PLAN_END_MARGIN_FRAMES
    if end - start < 2:
        raise ConfigError("demo too short for a dataset plan episode")
    t = truth.frame_time_s[start:end]
    dt = 1.0 / float(spec.frame_rate)
    # UMI calls .timestamp() on its naive start time (local time zone); we fix UTC.
    t0 = umi_start_datetime(spec).replace(tzinfo=UTC).timestamp()
    tcp = _tcp_pose(t, spec.seed)
    return {
        "episode_timestamps": (t0 + start * dt + np.arange(end - start) * dt).astype(np.float64),
        "grippers": [
            {
                "tcp_pose": tcp,
                "gripper_width": gripper_width(t, spec.seed),
                "demo_start_pose": tcp[0].copy(),
                "demo_end_pose": tcp[-1].copy(),
            }
        ],
        "cameras": [{"video_path": f"{demo_dir}/raw_video.mp4", "video_start_end": (start, end)}],
    }


def hostile_pickle_marker(path: Path) -> Path:
    """The file :func:`write_hostile_pickle`'s payload creates if the pickle is ever loaded."""
    path = Path(path)
    return path.with_name(path.name + ".executed")


def write_hostile_pickle(path: Path) -> None:
    """Write a dataset-plan-looking pickle whose *loading* runs ``os.system`` (it would
    ``touch`` :func:`hostile_pickle_marker`). Writing it executes nothing: the opcodes are
    assembled by hand (protocol 2): ``[{"episode_timestamps": os.system("touch ...")}]``.
    """
    path = Path(path)
    command = f"touch {shlex.quote(str(hostile_pickle_marker(path).resolve()))}"
    cmd = command.encode("utf-8")
    data = (
        b"\x80\x02"  # PROTO 2
        b"]"  # EMPTY_LIST
        b"}"  # EMPTY_DICT
        b"X" + len(b"episode_timestamps").to_bytes(4, "little") + b"episode_timestamps"
        b"cos\nsystem\n"  # GLOBAL os.system
        b"X" + len(cmd).to_bytes(4, "little") + cmd + b"\x85"  # BINUNICODE, TUPLE1
        b"R"  # REDUCE -> os.system(command)
        b"s"  # SETITEM
        b"a"  # APPEND
        b"."  # STOP
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_bytes(data)
    tmp.replace(path)
