"""The deployment observation builder against the training dataset.

Parity: an episode of a real export is replayed as live streams (audio in random blocks of
1 to 4800 samples, every delivery late by up to 5 ms, frames delivered 125 ms after
capture) and each sampled observation is compared with ``ManiwavDataset``'s sample at the
same anchor frame. The exports are made by the real pipeline from the real GoPro fixture
(29.97 fps) and from generated 59.94 and 30 fps recordings.
"""

from __future__ import annotations

from dataclasses import replace
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from _export_support import SPEC, make_workspace  # noqa: E402
from conftest import FIXTURES  # noqa: E402

from maniwav_data.deploy import (  # noqa: E402
    ObservationBuilder,
    StreamGapError,
    StreamLateError,
    StreamRateError,
    TrainingSpec,
)
from maniwav_data.deploy.replay import ReplayConfig, export_streams, replay  # noqa: E402
from maniwav_data.errors import ConfigError  # noqa: E402
from maniwav_data.synth import Tap  # noqa: E402
from maniwav_data.torch import DatasetConfig, ManiwavDataset, SamplerConfig  # noqa: E402
from maniwav_data.torch.observation import NoiseReduction  # noqa: E402
from maniwav_data.torch.store import ExportReader  # noqa: E402

RATE = 48_000


def _export(ws_root: Path, latency_s: float) -> Path:
    from maniwav_data.export import export_workspace

    out = ws_root / "export" / "dataset.zarr.zip"
    export_workspace(ws_root, "umi-zarr", out, latency=latency_s, require_poses=True, force=True)
    return out


@pytest.fixture(scope="module")
def exports(tmp_path_factory) -> dict[str, Path]:
    """umi-zarr exports with poses: the real HERO7 clip (29.97 fps), generated 59.94 fps
    and generated 30 fps recordings (and the 59.94 fps recording itself)."""
    from maniwav_data import Workspace, ingest
    from maniwav_data.store.episodes import write_episodes
    from maniwav_data.synth.episodes import frame_range_episodes

    root = tmp_path_factory.mktemp("deploy")
    out = {}
    real = root / "real"
    summary = ingest([FIXTURES / "gopro" / "hero7.mp4"], real / "ws", workers=1)
    assert not summary.failed, summary.failed
    ws = Workspace.open(real / "ws")
    episodes, poses = frame_range_episodes(ws, lambda n: [(20, 150)], rng=np.random.default_rng(5))
    write_episodes(ws.location, episodes, poses)
    out["hero7-29.97"] = _export(real / "ws", 0.04)
    short = replace(SPEC, duration_s=2.6, taps=(Tap(1.2, 0.6),))
    gen = make_workspace(root / "g5994", SPEC, frames=((4, 236),))
    out["gen-59.94"] = _export(gen.root, 0.05)
    out["gen-59.94.mp4"] = root / "g5994" / "src" / "GX010001.MP4"
    gen30 = make_workspace(root / "g30", replace(short, frame_rate=Fraction(30)), frames=((3, 70),))
    out["gen-30"] = _export(gen30.root, 0.05)
    return out


def _anchors(ds: ManiwavDataset, episode: int, n: int) -> list[int]:
    """``n`` anchors (episode frame numbers) spread over the episode's samples, the first
    (its windows reach before the episode) and the last included."""
    rows = np.flatnonzero(ds.index[:, 3] == episode)
    picks = rows[np.linspace(0, len(rows) - 1, n).round().astype(int)]
    return [int(ds.index[i, 0] - ds.index[i, 1]) for i in picks]


def _check_parity(
    export: Path, config: DatasetConfig, n_anchors: int, seed: int, offset_error_s: float = 0.0
) -> int:
    ds = ManiwavDataset(export, config)
    builder = ObservationBuilder.from_export(export, config, latency=ds.offset_s + offset_error_s)
    rng = np.random.default_rng(seed)
    checked = 0
    with ExportReader(export) as reader:
        start = int(ds.index[ds.index[:, 3] == 0][0, 1])
        for anchor, obs in replay(
            builder, export_streams(reader, 0), _anchors(ds, 0, n_anchors), rng, ReplayConfig()
        ):
            sample = ds[int(np.flatnonzero(ds.index[:, 0] == start + anchor)[0])]["obs"]
            assert set(obs) == set(sample)
            for key, value in sample.items():
                got = obs[key]
                assert got.dtype == value.dtype and got.shape == value.shape, key
                if key == "camera0_rgb" or (
                    key.startswith("mic_") and config.audio_features == "raw"
                ):
                    assert torch.equal(got, value), (key, anchor)  # bit for bit
                else:
                    np.testing.assert_allclose(got.numpy(), value.numpy(), rtol=0, atol=1e-6)
            checked += 1
    return checked


@pytest.mark.parametrize("name", ["hero7-29.97", "gen-59.94", "gen-30"])
@pytest.mark.parametrize("features", ["raw", "ast", "log_mel"])
def test_replayed_streams_give_the_training_samples(
    exports: dict[str, Path], name: str, features: str
) -> None:
    n = 4 if features == "log_mel" else 6
    seed = ["raw", "ast", "log_mel"].index(features)
    assert _check_parity(exports[name], DatasetConfig(audio_features=features), n, seed) == n


def test_the_parity_check_sees_one_sample_of_offset(exports: dict[str, Path]) -> None:
    """The comparison is not blind: a deployment offset one sample off fails it."""
    with pytest.raises(AssertionError, match="mic_0"):
        _check_parity(exports["gen-59.94"], DatasetConfig(audio_features="raw"), 3, 0, 1 / RATE)


def test_parity_holds_with_both_channels_and_maniwavs_window_end(exports: dict[str, Path]) -> None:
    config = DatasetConfig(
        audio_features="raw",
        audio_channels=("environment", "contact"),
        sampler=SamplerConfig(obs_horizon=3, obs_stride=2, audio_end_after_frame_s=1 / 60),
    )
    assert _check_parity(exports["gen-59.94"], config, 5, 7) == 5


def test_noise_reduction_is_applied_identically(exports: dict[str, Path]) -> None:
    """With ``noise_reduction`` the training window and the deployed one go through the
    same noisereduce call (ManiWAV's deployment parameters): equal, and different from
    the window without it."""
    import noisereduce

    export = exports["gen-59.94"]
    nr = NoiseReduction()
    config = DatasetConfig(audio_features="raw", noise_reduction=nr)
    assert _check_parity(export, config, 2, 3) == 2
    plain = ManiwavDataset(export, DatasetConfig(audio_features="raw"))
    reduced = ManiwavDataset(export, config)
    i = int(np.flatnonzero(plain.index[:, 0] - plain.index[:, 1] >= 130)[0])  # a full window
    clean = plain[i]["obs"]["mic_0"].numpy()
    theirs = noisereduce.reduce_noise(
        y=clean, sr=RATE, thresh_n_mult_nonstationary=1, stationary=False
    )
    np.testing.assert_array_equal(reduced[i]["obs"]["mic_0"].numpy(), theirs)
    assert not np.array_equal(theirs, clean)
    # a window reaching before the episode: its padding stays zeros, never NaN
    first = reduced[0]["obs"]["mic_0"].numpy()
    assert np.isfinite(first).all() and not first[:1000].any()


def test_normalized_observation_is_the_training_normalizer_applied(
    exports: dict[str, Path],
) -> None:
    export = exports["gen-59.94"]
    config = DatasetConfig(audio_features="ast")
    ds = ManiwavDataset(export, config)
    normalizer = ds.get_normalizer()
    builder = ObservationBuilder.from_export(
        export, config, latency=ds.offset_s, normalizer=normalizer
    )
    with ExportReader(export) as reader:
        streams = export_streams(reader, 0)
        times = streams.frame_time_s
        anchor, _ = next(replay(builder, streams, [40], np.random.default_rng(1)))
        normed = builder.observation(float(times[anchor]), normalize=True)
    # the builder took the AST spectrogram range from the normalizer's spec_stats
    assert builder.config.ast.spec_min == normalizer.spec_stats["mic_0"]["min"]
    tuned = ManiwavDataset(export, replace(config, ast=builder.config.ast))
    i = int(np.flatnonzero(ds.index[:, 0] == int(ds.index[0, 1]) + anchor)[0])
    expected = normalizer.normalize(tuned[i]["obs"])
    for key, value in expected.items():
        np.testing.assert_allclose(normed[key].numpy(), value.numpy(), rtol=0, atol=1e-6)


def _maniwav_window(
    audio: np.ndarray, t0: float, t_call: float, block: int = 800
) -> tuple[int, np.ndarray]:
    """ManiWAV's deployment rule (``umi_env.get_obs``): the last 120 blocks of 800 samples
    received by the time of the call; a block arrives when its last sample is captured.
    Returns the window's end sample and the window."""
    received = int(np.floor((t_call - t0) * RATE / block))  # whole blocks delivered
    end = received * block
    lo = end - 120 * block
    out = np.zeros(120 * block, np.float32)
    out[max(0, -lo) :] = audio[max(0, lo) : end]
    return end, out


def test_maniwavs_rule_is_off_by_the_camera_latency_and_ours_is_not(
    exports: dict[str, Path],
) -> None:
    """Frames reach the policy 125 ms after capture (ManiWAV's ``camera_obs_latency``). The
    last 120 received blocks then end 125 ms after the frame's capture, not where the
    training window ends (ManiWAV's end rule: the end of the frame's block); the builder's
    window is the training window."""
    export = exports["gen-59.94"]
    latency_s = 0.125
    config = DatasetConfig(
        audio_features="raw", sampler=SamplerConfig(audio_end_after_frame_s=1 / 60)
    )
    ds = ManiwavDataset(export, config)
    builder = ObservationBuilder.from_export(export, config, latency=ds.offset_s)
    opts = ReplayConfig(camera_delivery_s=latency_s, jitter_s=0.0)
    start = int(ds.index[0, 1])
    with ExportReader(export) as reader:
        streams = export_streams(reader, 0)
        times = streams.frame_time_s
        checked = 0
        for anchor, obs in replay(
            builder, streams, [125, 150, 175], np.random.default_rng(2), opts
        ):
            i = int(np.flatnonzero(ds.index[:, 0] == start + anchor)[0])
            training = ds[i]["obs"]["mic_0"].numpy()
            assert torch.equal(obs["mic_0"], ds[i]["obs"]["mic_0"])
            _, hi = ds.describe(i).audio_window
            # the frame is handed to the policy when it arrives, 125 ms after capture
            end, theirs = _maniwav_window(
                streams.audio[:, 0], streams.audio_t0_s, float(times[anchor]) + latency_s
            )
            # theirs ends when the frame arrived; the training window ends the audio-video
            # offset after the frame's capture, plus one block (the end rule): the shift is
            # the camera latency less those, to within the block their window snaps to
            shift_s = (end - hi) / RATE
            assert abs(shift_s - (latency_s - ds.offset_s - 1 / 60)) <= 800 / RATE
            assert not np.array_equal(theirs, training)
            # their window is the training window moved by the shift, where both have audio
            k = end - hi
            np.testing.assert_array_equal(
                theirs[: len(theirs) - k][-40_000:], training[k:][-40_000:]
            )
            checked += 1
    assert checked == 3


# ---- errors ---------------------------------------------------------------------------------

FPS = Fraction(60000, 1001)
SPEC16 = TrainingSpec(RATE, ("contact",), 16, FPS)
RAW = DatasetConfig(audio_features="raw", sampler=SamplerConfig(audio_window_s=0.5))


def _image(k: int) -> np.ndarray:
    return np.full((16, 16, 3), k % 256, np.uint8)


def _feed(
    builder: ObservationBuilder,
    seconds: float,
    audio_rate: float = RATE,
    fps: float = float(FPS),
    block: int = 800,
    skip_blocks: tuple[int, ...] = (),
    skip_frames: tuple[int, ...] = (),
) -> np.ndarray:
    """Synthetic streams on one clock from t = 10 s: a ramp signal, numbered frames,
    poses and widths at 100 Hz. Returns the signal."""
    n = int(seconds * RATE)
    signal = (np.arange(n) % 1000).astype(np.float32) / 1000
    t0 = 10.0
    for k in range(int((seconds + 1) * 100) + 1):
        t = t0 - 0.5 + k / 100
        builder.add_pose(t, np.array([0.1, 0.0, k * 1e-3, 0.0, 0.0, 0.1]))
        builder.add_gripper(t, 0.05)
    events = []
    for j in range(n // block):
        if j not in skip_blocks:
            events.append((t0 + (j + 1) * block / audio_rate, 0, j))
    for k in range(int((seconds - 0.3) * fps)):
        if k not in skip_frames:
            events.append((t0 + 0.3 + k / fps, 1, k))
    for _, kind, j in sorted(events):
        if kind == 0:
            builder.add_audio(t0 + j * block / audio_rate, signal[j * block : (j + 1) * block])
        else:
            builder.add_frame(t0 + 0.3 + j / fps, _image(j))
    return signal


def test_late_streams_are_one_clear_error() -> None:
    builder = ObservationBuilder(SPEC16, RAW, latency=0.05)
    with pytest.raises(StreamLateError, match="no camera frame"):
        builder.observation()
    _feed(builder, 2.0)
    newest = builder.newest_frame_s()
    assert newest is not None
    # the newest frame's audio (50 ms after it) has not arrived: the audio is late
    with pytest.raises(StreamLateError, match="audio is late"):
        builder.observation(newest)
    ready = builder.ready_time_s()
    # audio is received up to 12.0 s; a frame's window ends 50 ms after it
    assert ready is not None and ready < newest and 12.0 - 0.05 - 1 / 59.94 < ready <= 11.95
    assert builder.observation(ready)["mic_0"].shape == (24_000,)
    with pytest.raises(StreamLateError, match="camera is late"):
        builder.observation(newest + 0.2)
    # and one asked for long ago: its frames are no longer held
    with pytest.raises(StreamGapError, match="held any more"):
        builder.observation(newest - 10.0)
    # poses stop before the frames' times
    late_pose = ObservationBuilder(SPEC16, RAW)
    late_pose.add_pose(9.0, np.zeros(6))
    late_pose.add_gripper(9.0, 0.0)
    late_pose.add_audio(9.0, np.zeros(48_000, np.float32))
    late_pose.add_frame(9.5, _image(0))
    with pytest.raises(StreamLateError, match="robot pose is late"):
        late_pose.observation()


def test_gaps_are_one_clear_error() -> None:
    builder = ObservationBuilder(SPEC16, RAW)
    with pytest.raises(StreamGapError, match="audio has a gap"):
        _feed(builder, 2.0, skip_blocks=(40,))
    # the error stays until the builder is reset: the control loop sees it too
    with pytest.raises(StreamGapError, match="audio has a gap"):
        builder.observation()
    builder.reset()
    _feed(builder, 2.0, skip_frames=(50,))
    ready = builder.ready_time_s()
    assert ready is not None
    info = builder.describe(ready)
    # an observation whose image steps need the dropped frame says so
    t_53 = 10.3 + 53 / float(FPS)
    assert info.current_frame > 53
    with pytest.raises(StreamGapError, match=r"camera frame 50 .* was dropped"):
        builder.observation(t_53)
    out_of_order = ObservationBuilder(SPEC16, RAW)
    out_of_order.add_frame(1.0, _image(0))
    with pytest.raises(StreamGapError, match="out of order"):
        out_of_order.add_frame(0.99, _image(1))


def test_wrong_rates_are_one_clear_error() -> None:
    with pytest.raises(StreamRateError, match="audio arrives at about 441"):
        _feed(ObservationBuilder(SPEC16, RAW), 2.0, audio_rate=44_100)
    with pytest.raises(StreamRateError, match=r"camera runs at 30\.00 fps"):
        _feed(ObservationBuilder(SPEC16, RAW), 2.0, fps=30.0)
    with pytest.raises(StreamRateError, match="faster than"):
        _feed(ObservationBuilder(SPEC16, RAW), 2.0, fps=120.0)


def test_buffers_wrap_around_and_stay_exact() -> None:
    """Twenty seconds through buffers that hold about three: every window is still the
    signal at the block rule's samples, with the same arrays (memory does not grow)."""
    builder = ObservationBuilder(SPEC16, RAW, latency=0.02, history_s=0.5)
    audio_bytes = builder._audio.buffer.nbytes
    signal = _feed(builder, 20.0, block=333)
    assert builder._audio.buffer.nbytes == audio_bytes
    ready = builder.ready_time_s()
    assert ready is not None
    info = builder.describe(ready)
    lo, hi = info.audio_window
    got = builder.observation(ready)["mic_0"].numpy()
    np.testing.assert_array_equal(got, signal[lo:hi])
    expected_hi = int(np.round((info.frame_time_s + 0.02 - 10.0) * RATE))
    assert hi == expected_hi
    np.testing.assert_array_equal(
        builder.observation(ready)["camera0_rgb"].numpy()[-1, 0],
        np.full((16, 16), (info.current_frame % 256) / 255, np.float32),
    )


def test_a_video_frame_is_cropped_and_resized_as_the_export_does(tmp_path: Path) -> None:
    """A PyAV frame in the camera's YUV goes through the export's filter chain: the same
    pixels as the export's decoding of that frame (before its JPEG)."""
    import av

    from maniwav_data.deploy.images import square_resize
    from maniwav_data.media.frames import FrameRequest, _graph

    path = FIXTURES / "gopro" / "hero7.mp4"
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        frame = next(container.decode(stream))
        graph = _graph(stream, FrameRequest(size=(224, 224), center_crop_square=True))
        assert graph is not None
        graph.push(frame)
        exported = graph.pull().to_ndarray()
        ours = square_resize(frame, 224)
    np.testing.assert_array_equal(ours, exported)
    rgb = square_resize(frame.to_ndarray(format="rgb24"), 224)
    assert rgb.shape == (224, 224, 3) and np.abs(rgb.astype(int) - exported).mean() < 3


def test_check_deploy_replays_the_recording_itself(
    exports: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    """``maniwav check-deploy``: the recording decoded again and replayed as live streams
    gives the training samples' audio, features and poses exactly; images differ by the
    export's JPEG only (PSNR above 40 dB)."""
    import json

    from maniwav_cli.app import main

    mp4, export = exports["gen-59.94.mp4"], exports["gen-59.94"]
    argv = ["check-deploy", str(mp4), "--export", str(export), "--features", "ast"]
    assert main([*argv, "--samples", "3", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    data = doc["result"]
    assert len(data["times"]) == 3 and data["offset_source"] == "export"
    worst = data["max_abs_diff"]
    assert worst["mic_0"] == 0.0 and worst["robot0_eef_pos"] == 0.0
    assert 0 < worst["camera0_rgb"] < 0.1 and worst["camera0_rgb_psnr_db"] > 40
    assert data["options"]["builder"]["audio_features"] == "ast"
    # full-size frames, cropped and resized by the builder itself (in RGB)
    assert main([*argv, "--samples", "2", "--full-size", "--json"]) == 0
    full = json.loads(capsys.readouterr().out)["result"]["max_abs_diff"]
    assert full["mic_0"] == 0.0 and 0 < full["camera0_rgb"] < 0.2
    # another offset than training's shows up in the audio
    assert main([*argv, "--samples", "2", "--latency", "0.07", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["result"]["max_abs_diff"]["mic_0"] > 0.01
    # a recording that is not in the export: one line, non-zero exit
    other = exports["hero7-29.97"]
    assert main(["check-deploy", str(mp4), "--export", str(other)]) == 6
    err = capsys.readouterr().err
    assert "the export has no episode of" in err and err.count("\n") == 1


def test_one_check_deploy_sample_shows_a_wrong_latency(exports: dict[str, Path]) -> None:
    """An episode's first frames have their window before the episode's audio: zeros on
    both sides whatever the latency. The sampled frames are ones whose training window
    holds audio, so even one sample tells a latency 10 ms off (issue 30's review)."""
    from maniwav_data.config.deploy import DeployCheckConfig
    from maniwav_data.deploy.check import check_deploy

    mp4, export = exports["gen-59.94.mp4"], exports["gen-59.94"]
    config = DatasetConfig(audio_features="raw")
    one = DeployCheckConfig(samples=1)
    ds = ManiwavDataset(export, config)
    for error_s in (-0.01, 0.01):
        report = check_deploy(mp4, export, one, dataset=config, latency=ds.offset_s + error_s)
        assert len(report.times) == 1
        assert report.times[0].max_abs_diff["mic_0"] > 0.01, (error_s, report.times[0])
    right = check_deploy(mp4, export, one, dataset=config)
    assert right.times[0].max_abs_diff["mic_0"] == 0.0


def test_check_deploy_samples_frames_whose_window_holds_audio(exports: dict[str, Path]) -> None:
    """Every sampled training window lies inside its episode's audio; where no window
    fits (the 30 fps episode's samples all reach before its audio), each sampled one
    still holds some."""
    from maniwav_data.deploy.check import sample_rows

    for name, whole in (("gen-59.94", True), ("gen-30", False)):
        ds = ManiwavDataset(exports[name], DatasetConfig(audio_features="raw"))
        rows = np.flatnonzero(ds.index[:, 3] == 0)
        picks = sample_rows(ds, rows, 4)
        assert len(picks) == 4 and len(set(picks.tolist())) == 4
        for i in picks.tolist():
            info = ds.describe(i)
            (lo, hi), (v_lo, v_hi) = info.audio_window, info.audio_valid
            if whole:
                assert v_lo <= lo and hi <= v_hi, (i, info)
            else:
                assert lo < v_lo < hi <= v_hi, (i, info)
        assert len(sample_rows(ds, rows, 10_000)) <= len(rows)


def test_check_deploy_results_are_on_stdout_and_in_the_json(
    exports: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    """Per sampled frame, one line on stdout (stderr stays for progress and errors); with
    --json the rows are the summary's ``times``, valid against its schema."""
    import json

    from maniwav_cli.app import main

    from maniwav_data.errors import SchemaError
    from maniwav_data.store.schema import validate

    mp4, export = exports["gen-59.94.mp4"], exports["gen-59.94"]
    argv = ["check-deploy", str(mp4), "--export", str(export), "--features", "raw"]
    assert main([*argv, "--samples", "2"]) == 0
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert len(lines) == 3 and err == "", (out, err)
    assert all(" frame " in line and "mic_0 0," in line for line in lines[:2])
    assert lines[2].startswith("2 observation(s) of 1 episode(s)")
    assert main([*argv, "--samples", "2", "--json"]) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)
    validate(doc, "cli_summary")
    assert doc["command"] == "check-deploy" and len(doc["result"]["times"]) == 2
    del doc["result"]["times"][0]["max_abs_diff"]
    with pytest.raises(SchemaError, match="max_abs_diff"):
        validate(doc, "cli_summary")


def test_check_deploy_features_are_a_checked_choice(
    exports: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    """--features lists the library's feature kinds in its help and suggests the close one
    for a typo, naming the option (not the library's parameter)."""
    import re

    from maniwav_cli.app import main
    from maniwav_cli.deploy import DEPLOY_OPTIONS

    from maniwav_data.config import choices_of
    from maniwav_data.torch import AUDIO_FEATURES as LIBRARY_FEATURES

    assert choices_of(DEPLOY_OPTIONS.cls, "audio_features") == LIBRARY_FEATURES
    assert main(["check-deploy", "--help"]) == 0
    assert re.search(r"--features <log_mel\|ast\|raw>", capsys.readouterr().out)
    mp4, export = exports["gen-59.94.mp4"], exports["gen-59.94"]
    assert main(["check-deploy", str(mp4), "--export", str(export), "--features", "astt"]) == 2
    err = capsys.readouterr().err
    assert "'--features'" in err and "Did you mean 'ast'?" in err, err
    assert "audio_features" not in err and err.count("\n") == 1


class _FakeUmiEnv:
    """What ManiWAV's ``UmiEnv`` holds after ``get_obs()`` at time ``now``, from recorded
    streams: the last 30 frames with their capture stamps (delivered 125 ms after
    capture), the last 120 blocks of 800 samples stamped with the callback's
    ``time.time()`` (a block's last sample in, plus a 0.2-3 ms scheduling delay) and the
    robot state at the frames' times."""

    def __init__(self, streams, rng: np.random.Generator) -> None:
        # the microphone runs half a second before the episode (what it heard then is
        # outside the episode: zeros in training, and zeros here)
        lead = np.zeros((RATE // 2, streams.audio.shape[1]), np.float32)
        streams = replace(
            streams,
            audio=np.concatenate([lead, streams.audio]),
            audio_t0_s=streams.audio_t0_s - 0.5,
        )
        self.s = streams
        self.frames = list(streams.frames)
        n_blocks = len(streams.audio) // 800
        ends = streams.audio_t0_s + (np.arange(n_blocks) + 1) * 800 / RATE
        self.block_stamps = ends + rng.uniform(0.0002, 0.003, n_blocks)

    def get_obs(self, now: float) -> tuple[dict, dict, dict, np.ndarray]:
        t = self.s.frame_time_s
        arrived = np.flatnonzero(t + 0.125 <= now)[-30:]
        camera = {"color": np.stack([self.frames[k] for k in arrived]), "timestamp": t[arrived]}
        got = np.flatnonzero(self.block_stamps <= now)[-120:]
        blocks = np.stack([self.s.audio[j * 800 : (j + 1) * 800] for j in got])
        mic = {"audio_block": blocks, "timestamp": self.block_stamps[got]}
        obs = {
            "camera0_rgb": camera["color"][-2:],
            "mic_0": blocks[..., 0],
            "mic_1": blocks[..., 1],
            "robot0_eef_pos": self.s.poses[arrived, :3],
            "robot0_eef_rot_axis_angle": self.s.poses[arrived, 3:],
            "robot0_gripper_width": self.s.gripper_m[arrived, None],
            "timestamp": t[arrived[-2:]],
        }
        return obs, camera, mic, t[arrived]


def test_the_maniwav_env_adapter_gives_the_training_observation(
    exports: dict[str, Path],
) -> None:
    """Fed from what ``UmiEnv.get_obs()`` leaves (at 10 Hz), the observation has the
    training sample's images and poses exactly, and its audio window within the stamps'
    callback delay of the training window (ManiWAV's own rule is off by the 125 ms camera
    latency, see above)."""
    from maniwav_data.deploy.maniwav_env import UmiEnvFeeder

    export = exports["gen-59.94"]
    config = DatasetConfig(audio_features="raw", audio_channels=("contact", "environment"))
    ds = ManiwavDataset(export, config)
    builder = ObservationBuilder.from_export(
        export, config, latency=ds.offset_s, audio_clock="earliest"
    )
    feeder = UmiEnvFeeder(builder)
    start = int(ds.index[0, 1])
    n_samples = int(np.sum(ds.index[:, 3] == 0))
    with ExportReader(export) as reader:
        env = _FakeUmiEnv(export_streams(reader, 0), np.random.default_rng(4))
    checked = 0
    for now in np.arange(float(env.s.frame_time_s[0]) + 0.3, float(env.s.frame_time_s[-1]), 0.1):
        obs, camera, mic, robot_t = env.get_obs(float(now))
        feeder.feed(obs, camera=camera, mic=mic, robot_timestamps=robot_t)
        try:
            got = feeder.observation()
        except StreamLateError:
            continue
        c = builder.describe(builder.ready_time_s()).current_frame
        if c >= n_samples:
            continue  # no training sample there (the action horizon runs past the end)
        sample = ds[int(np.flatnonzero(ds.index[:, 0] == start + c)[0])]["obs"]
        assert torch.equal(got["camera0_rgb"], sample["camera0_rgb"])
        for key in ("robot0_eef_pos", "robot0_eef_rot_axis_angle", "robot0_gripper_width"):
            assert torch.equal(got[key], sample[key]), key
        for key in ("mic_0", "mic_1"):
            ours, theirs = got[key].numpy(), sample[key].numpy()
            # the window is the training window moved by at most the callback delay
            # (0.2-3 ms: 10-144 samples), which the stamps cannot tell from capture
            shifts = [
                s
                for s in range(-150, 151)
                if np.array_equal(ours[20_000 + s : 90_000 + s], theirs[20_000:90_000])
            ]
            assert len(shifts) == 1 and abs(shifts[0]) <= 0.003 * RATE, (key, shifts)
        checked += 1
    assert checked >= 5
    with pytest.raises(ConfigError, match="last_microphone_data"):
        feeder.feed(obs, camera=camera)


def test_a_clip_written_on_the_deployment_stamps_calibrates_the_rig(tmp_path: Path) -> None:
    """The latency procedure end to end: frames stamped 30 ms late by the rig's camera
    path, audio stamped right; the clip written on those stamps calibrates to the offset
    the builder must apply (the recording's 50 ms less the camera stamps' 30 ms), and the
    builder reads it, and the camera latency, from the calibration.json."""
    import json

    from maniwav_data import Workspace, ingest
    from maniwav_data.calibrate.run import calibrate_latency
    from maniwav_data.deploy import DeployLatency
    from maniwav_data.deploy.record import write_clip
    from maniwav_data.media.frames import FrameRequest, iter_frames
    from maniwav_data.synth import RecordingSpec, write_recording

    spec = RecordingSpec(
        duration_s=5.0,
        audio_latency_s=0.05,
        taps=(Tap(1.2, 0.6), Tap(2.4, 0.6), Tap(3.6, 0.6)),
        seed=1,
    )
    write_recording(tmp_path / "src" / "tap.mp4", spec)
    assert not ingest([tmp_path / "src"], tmp_path / "ws", workers=1).failed
    ws = Workspace.open(tmp_path / "ws")
    rec = ws.recordings()[0]
    times = ws.frame_times_s(rec.recording_id)
    pts, _ = ws.frame_pts(rec.recording_id)
    audio = ws.read_audio(rec.recording_id, 0, rec.n_samples)
    clock = 1000.0  # the rig's monotonic clock
    frames = (
        (clock + float(times[k]) + 0.03, image)
        for k, image in iter_frames(rec, pts, 0, rec.n_frames, FrameRequest())
    )
    clip = write_clip(
        tmp_path / "rig.mp4", frames, audio, clock + rec.audio_start_s, rec.sample_rate_hz
    )
    calibration = tmp_path / "calibration.json"
    calibrate_latency(clip, calibration)
    doc = json.loads(calibration.read_text())
    assert doc["audio_video_offset_s"] == pytest.approx(0.02, abs=0.5 / 59.94)
    latency = DeployLatency.resolve(str(calibration), None)
    assert latency.audio_video_offset_s == doc["audio_video_offset_s"]
    assert latency.camera_latency_s == doc["image_latency_s"] == 0.0
    assert latency.source == str(calibration)
    with pytest.raises(ConfigError, match="start the microphone before the camera"):
        write_clip(tmp_path / "late.mp4", [(5.0, audio[:8, :1])], audio, 5.5, RATE)


def test_streams_fed_from_their_own_threads(exports: dict[str, Path]) -> None:
    """Camera, microphone and robot each feed from a thread of their own (in their own
    order, interleaved however the scheduler likes) while the main thread takes
    observations: every observation taken equals the training sample of its frame."""
    import threading
    import time

    export = exports["gen-59.94"]
    config = DatasetConfig(audio_features="raw")
    ds = ManiwavDataset(export, config)
    builder = ObservationBuilder.from_export(export, config, latency=ds.offset_s, history_s=4.0)
    with ExportReader(export) as reader:
        s = export_streams(reader, 0)
        frames = list(s.frames)
    rng = np.random.default_rng(9)
    cuts = np.cumsum(rng.integers(1, 4801, len(s.audio) // 2))
    cuts = np.concatenate([[0], cuts[cuts < len(s.audio)], [len(s.audio)]])
    errors: list[BaseException] = []

    def run(fn) -> threading.Thread:
        def guarded() -> None:
            try:
                fn()
            except BaseException as err:  # surfaced in the main thread below
                errors.append(err)

        return threading.Thread(target=guarded)

    def camera() -> None:
        for k, image in enumerate(frames):
            builder.add_frame(float(s.frame_time_s[k]), image)
            time.sleep(0.002)  # paced, so that observations are taken along the way

    def mic() -> None:
        for a, b in zip(cuts[:-1].tolist(), cuts[1:].tolist(), strict=True):
            builder.add_audio(s.audio_t0_s + a / RATE, s.audio[a:b])
            time.sleep(0.002)

    def robot() -> None:
        for k, t in enumerate(s.frame_time_s.tolist()):
            builder.add_pose(t, s.poses[k])
            builder.add_gripper(t, float(s.gripper_m[k]))

    threads = [run(camera), run(mic), run(robot)]
    for t in threads:
        t.start()
    taken = []
    while any(t.is_alive() for t in threads):
        try:
            ready = builder.ready_time_s()
        except StreamLateError:
            ready = None
        if ready is not None:
            taken.append((builder.describe(ready).current_frame, builder.observation(ready)))
        time.sleep(0.005)  # a 200 Hz control loop
    for t in threads:
        t.join()
    assert not errors, errors
    start = int(ds.index[0, 1])
    n_samples = int(np.sum(ds.index[:, 3] == 0))
    compared = 0
    for c, obs in taken:
        if c < n_samples:
            sample = ds[int(np.flatnonzero(ds.index[:, 0] == start + c)[0])]["obs"]
            for key, value in sample.items():
                assert torch.equal(obs[key], value), (key, c)
            compared += 1
    assert compared >= 3


def test_clocks_some_ppm_off_keep_frames_and_audio_aligned() -> None:
    """Two minutes of a camera 200 ppm fast and a microphone whose sample clock is 100 ppm
    slow against the stamps' clock: frame indices stay consecutive and the window stays
    within a millisecond of the stamps' time (without following the stamps it would be
    12 ms off by then)."""
    builder = ObservationBuilder(SPEC16, RAW, latency=0.02)
    fps = float(FPS) * (1 + 200e-6)
    stretch = 1 + 100e-6  # a sample lasts this much longer than 1 / RATE on the stamps' clock
    n = 120 * RATE
    t0 = 50.0
    events = [(t0 + (j + 1) * 800 / RATE * stretch, 0, j) for j in range(n // 800)]
    events += [(t0 + 0.3 + k / fps, 1, k) for k in range(int(119.5 * fps))]
    for k in range(121 * 100):
        builder.add_pose(t0 + k / 100, np.zeros(6))
        builder.add_gripper(t0 + k / 100, 0.0)
    block = np.zeros(800, np.float32)
    for _, kind, j in sorted(events):
        if kind == 0:
            builder.add_audio(t0 + j * 800 / RATE * stretch, block)
        else:
            builder.add_frame(t0 + 0.3 + j / fps, _image(j))
    ready = builder.ready_time_s()
    assert ready is not None
    info = builder.describe(ready)
    assert info.current_frame == round((ready - t0 - 0.3) * fps)  # no index lost or doubled
    true_hi = (ready + 0.02 - t0) / stretch * RATE  # the sample the stamps put there
    assert abs(info.audio_window[1] - true_hi) <= 0.001 * RATE


def _load_maniwav_umi_env(repo: Path):
    """ManiWAV's ``umi/real_world/umi_env.py`` from a checkout, its ``get_obs`` runnable
    without hardware: the modules it imports for the robot, cameras, recorders and
    visualizer (none of which ``get_obs`` calls) are empty stand-ins; its interpolation
    utilities (which ``get_obs`` does call) are ManiWAV's own file."""
    import importlib.util
    import sys
    import types

    def load(name: str, path: Path):
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        return module

    stubs = {
        "audiomentations": [],
        "umi": [],
        "umi.common": [],
        "umi.real_world": [],
        "umi.real_world.rtde_interpolation_controller": ["RTDEInterpolationController"],
        "umi.real_world.wsg_controller": ["WSGController"],
        "umi.real_world.multi_uvc_camera": ["MultiUvcCamera", "VideoRecorder"],
        "umi.real_world.audio_recorder": ["AudioRecorder"],
        "umi.real_world.multi_mic": ["MultiMicrophone"],
        "umi.real_world.multi_camera_visualizer": ["MultiCameraVisualizer"],
        "diffusion_policy": [],
        "diffusion_policy.common": [],
        "diffusion_policy.common.timestamp_accumulator": [
            "TimestampActionAccumulator",
            "ObsAccumulator",
        ],
        "diffusion_policy.common.replay_buffer": ["ReplayBuffer"],
        "diffusion_policy.common.cv2_util": ["get_image_transform", "optimal_row_cols"],
        "umi.common.cv_util": ["draw_predefined_mask", "get_mirror_crop_slices"],
        "umi.common.usb_util": ["reset_all_elgato_devices", "get_sorted_v4l_paths"],
        "umi.common.pose_util": ["pose_to_pos_rot"],
    }
    saved = {name: sys.modules.get(name) for name in [*stubs, "umi.common.interpolation_util"]}
    try:
        for name, names in stubs.items():
            module = types.ModuleType(name)
            module.__path__ = []  # type: ignore[attr-defined]
            for attr in names:
                setattr(module, attr, object)
            sys.modules[name] = module
        load("umi.common.interpolation_util", repo / "umi" / "common" / "interpolation_util.py")
        return load("maniwav_umi_env", repo / "umi" / "real_world" / "umi_env.py").UmiEnv
    finally:
        for name, module in saved.items():
            if module is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = module


class _Ring:
    """A device as ``UmiEnv`` reads it (``get(k, out)``, ``get_all_state()``), over the
    recorded streams up to the time ``now`` the test sets."""

    is_ready = True

    def __init__(self, fn) -> None:
        self.fn = fn

    def get(self, k=None, out=None):
        return self.fn(k)

    def get_all_state(self):
        return self.fn(None)


def test_maniwavs_own_get_obs_feeds_the_builder(exports: dict[str, Path]) -> None:
    """ManiWAV's own ``UmiEnv.get_obs`` (its file, from ``MANIWAV_REPO``, a checkout of
    real-stanford/maniwav), on devices replaying the recorded streams at 10 Hz: fed from
    what it returns and leaves, the builder gives the training sample's images, poses to
    1e-6 (ManiWAV interpolates them to its target times) and the audio window within the
    callback delay of the training window."""
    import os

    from maniwav_data.deploy.maniwav_env import UmiEnvFeeder

    repo = os.environ.get("MANIWAV_REPO")
    if not repo:
        pytest.skip("MANIWAV_REPO (a checkout of real-stanford/maniwav) is not set")
    UmiEnv = _load_maniwav_umi_env(Path(repo))
    export = exports["gen-59.94"]
    config = DatasetConfig(audio_features="raw", audio_channels=("contact", "environment"))
    ds = ManiwavDataset(export, config)
    with ExportReader(export) as reader:
        fake = _FakeUmiEnv(export_streams(reader, 0), np.random.default_rng(4))
    s, clock = fake.s, {"now": 0.0}
    times = s.frame_time_s

    def camera(k):
        arrived = np.flatnonzero(times + 0.125 <= clock["now"])[-k:]
        return {
            0: {"color": np.stack([fake.frames[i] for i in arrived]), "timestamp": times[arrived]}
        }

    def mic(k):
        got = np.flatnonzero(fake.block_stamps <= clock["now"])[-k:]
        blocks = np.stack([s.audio[j * 800 : (j + 1) * 800] for j in got])
        return {0: {"audio_block": blocks, "timestamp": fake.block_stamps[got]}}

    def robot(_):
        known = np.flatnonzero(times <= clock["now"])
        return {
            "robot_timestamp": times[known],
            "ActualTCPPose": s.poses[known],
            "ActualQ": np.zeros((len(known), 6)),
            "ActualQd": np.zeros((len(known), 6)),
        }

    def gripper(_):
        known = np.flatnonzero(times <= clock["now"])
        return {"gripper_timestamp": times[known], "gripper_position": s.gripper_m[known]}

    env = object.__new__(UmiEnv)
    env.camera, env.microphone = _Ring(camera), _Ring(mic)
    env.robot, env.gripper = _Ring(robot), _Ring(gripper)
    fps = float(FPS)
    # the training's horizon and stride (2 steps, 3 frames apart) in ManiWAV's terms
    env.frequency = fps
    env.camera_obs_horizon = env.robot_obs_horizon = env.gripper_obs_horizon = 2
    env.camera_down_sample_steps = env.robot_down_sample_steps = 3
    env.gripper_down_sample_steps = 3
    env.mic_get_max_k, env.audio_device_id, env.align_camera_idx = 120, ["0"], 0
    env.mirror_crop, env.noise_cancellation, env.obs_accumulator = False, False, None
    env.last_camera_data = env.last_microphone_data = None

    builder = ObservationBuilder.from_export(
        export, config, latency=ds.offset_s, audio_clock="earliest"
    )
    feeder = UmiEnvFeeder(builder)
    start, n_samples = int(ds.index[0, 1]), int(np.sum(ds.index[:, 3] == 0))
    checked = 0
    # from just after the first frame arrives: get_obs hands over the last 7 frames only
    for now in np.arange(float(times[0]) + 0.13, float(times[-1]), 0.1):
        clock["now"] = float(now)
        obs = env.get_obs()  # ManiWAV's code
        assert obs["mic_0"].shape[1] == 800 and obs["camera0_rgb"].shape[0] == 2
        feeder.feed(obs, camera=env.last_camera_data[0], mic=env.last_microphone_data)
        try:
            got = feeder.observation()
        except StreamLateError:
            continue
        info = builder.describe(builder.ready_time_s())
        c = info.current_frame
        if c >= n_samples:
            continue
        sample = ds[int(np.flatnonzero(ds.index[:, 0] == start + c)[0])]["obs"]
        assert torch.equal(got["camera0_rgb"], sample["camera0_rgb"])
        for key in ("robot0_eef_pos", "robot0_eef_rot_axis_angle", "robot0_gripper_width"):
            np.testing.assert_allclose(got[key].numpy(), sample[key].numpy(), atol=1e-6)
        # where the window holds audio (after the episode's start), away from its edges
        a = max(0, info.audio_valid_from - info.audio_window[0]) + 200
        if len(sample["mic_0"]) - 200 - a >= 10_000:
            ours, theirs = got["mic_0"].numpy(), sample["mic_0"].numpy()
            shifts = [
                d
                for d in range(-150, 151)
                if np.array_equal(ours[a + d : -200 + d], theirs[a:-200])
            ]
            assert len(shifts) == 1 and abs(shifts[0]) <= 0.003 * RATE, shifts
            checked += 1
    assert checked >= 5
