"""``--format umi-zarr``: UMI's replay-buffer layout, exact audio blocks, UMI's codec config."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numcodecs
import numpy as np
import pytest
import zarr
from _export_support import (
    LATENCY_S,
    SPEC,
    Generated,
    expected_starts,
    make_workspace,
    psnr_db,
    reference_square,
    truth_audio,
)

from maniwav_data.errors import ExportError
from maniwav_data.export import ExportConfig, UmiZarrConfig, export_workspace
from maniwav_data.export.umi_zarr import UMI_JPEG_KEYS, UMI_JPEGXL_KEYS, Jpeg, JpegXl
from maniwav_data.store.schema import validate
from maniwav_data.synth import read_frame_index


@pytest.fixture(scope="module")
def gen(tmp_path_factory: pytest.TempPathFactory) -> Generated:
    return make_workspace(tmp_path_factory.mktemp("umi"))


# the zip with the default camera codec (JPEG), the folder with UMI's own (JPEG XL): every
# test below runs on both codecs and both stores
CODEC_OF = {"dataset.zarr.zip": "jpeg", "dataset.zarr": "jpegxl"}
UMI_KEYS = {"imagecodecs_jpeg": UMI_JPEG_KEYS, "imagecodecs_jpegxl": UMI_JPEGXL_KEYS}


@pytest.fixture(scope="module", params=list(CODEC_OF))
def exported(request: pytest.FixtureRequest, gen: Generated) -> tuple[Path, zarr.Group]:
    out = gen.root.parent / request.param
    options = ExportConfig(umi_zarr=UmiZarrConfig(camera_codec=CODEC_OF[request.param]))
    summary = export_workspace(gen.root, "umi-zarr", out, latency=LATENCY_S, config=options)
    assert summary.output == out and summary.warnings == ()
    store = zarr.storage.ZipStore(out, mode="r") if out.name.endswith(".zip") else out
    return out, zarr.open_group(store, mode="r")


def test_layout_matches_the_umi_replay_buffer(gen: Generated, exported):
    _, root = exported
    n = sum(e.n_frames for e in gen.episodes)
    np.testing.assert_array_equal(
        root["meta/episode_ends"][:], np.cumsum([e.n_frames for e in gen.episodes])
    )
    data = root["data"]
    shapes = {
        "camera0_rgb": ((n, 224, 224, 3), np.uint8),
        "robot0_eef_pos": ((n, 3), np.float32),
        "robot0_eef_rot_axis_angle": ((n, 3), np.float32),
        "robot0_gripper_width": ((n, 1), np.float32),
        "robot0_demo_start_pose": ((n, 6), np.float32),
        "robot0_demo_end_pose": ((n, 6), np.float32),
        "mic_0": ((n, 800), np.float32),
        "mic_1": ((n, 800), np.float32),
        "audio_frame_index": ((n,), np.int64),
        "frame_time_s": ((n,), np.float64),
    }
    for name, (shape, dtype) in shapes.items():
        assert data[name].shape == shape and data[name].dtype == dtype, name
    # UMI's ReplayBuffer asserts every data/ array shares the frame axis
    assert all(arr.shape[0] == n for _, arr in data.arrays())
    cam = data["camera0_rgb"]
    assert cam.chunks == (1, 224, 224, 3)
    assert root["data/robot0_eef_pos"].compressors == ()
    validate(dict(root.attrs)["maniwav_export"], "export")
    assert root.attrs["maniwav_export"]["latency"] == {
        "audio_video_offset_s": LATENCY_S,
        "source": "given",
        "calibration_cameras": None,
        "other_camera_allowed": False,
    }


def test_frames_are_the_generators_centre_crop(gen: Generated, exported):
    _, root = exported
    cam = root["data/camera0_rgb"]
    ends = root["meta/episode_ends"][:]
    k = 0
    for ep, end in zip(gen.episodes, ends, strict=True):
        for local in (0, ep.n_frames // 2, ep.n_frames - 1):
            img = cam[end - ep.n_frames + local]
            index = ep.start_frame + local
            assert read_frame_index(img) == index
            assert psnr_db(img, reference_square(SPEC, index)) > 35
            k += 1
    assert k == 6


def test_audio_block_k_starts_at_frame_ks_timestamp_plus_the_latency(gen: Generated, exported):
    _, root = exported
    mic0, mic1 = root["data/mic_0"][:], root["data/mic_1"][:]
    base = 0
    for ep in gen.episodes:
        starts = expected_starts(gen, ep)
        # 800.8 samples per 59.94 fps frame: blocks follow the frames, no fixed 800 stride
        assert set(np.diff(starts)) == {800, 801}
        for k in range(ep.n_frames):
            want = truth_audio(gen, int(starts[k]), int(starts[k]) + 800)
            np.testing.assert_array_equal(mic0[base + k], want[:, 0])
            np.testing.assert_array_equal(mic1[base + k], want[:, 1])
        base += ep.n_frames


def test_a_tap_seen_at_frame_f_starts_block_f_when_the_latency_is_applied(gen: Generated, exported):
    _, root = exported
    mic0 = root["data/mic_0"]
    base = 0
    found = 0
    for ep in gen.episodes:
        for frame, onset in zip(
            gen.truth.tap_contact_frames, gen.truth.tap_sample_indices, strict=True
        ):
            if ep.start_frame <= frame < ep.stop_frame:
                block = mic0[base + frame - ep.start_frame]
                assert np.argmax(np.abs(block) > 0.1) < 4  # the transient opens the block
                before = mic0[base + frame - ep.start_frame - 1]
                assert np.abs(before).max() < 0.1
                np.testing.assert_array_equal(block, truth_audio(gen, onset, onset + 800)[:, 0])
                found += 1
        base += ep.n_frames
    assert found == 2


def test_continuous_audio_holds_every_block_at_its_frame_index(gen: Generated, exported):
    _, root = exported
    contact, environment = root["audio/contact"][:], root["audio/environment"][:]
    index = root["data/audio_frame_index"][:]
    mic0, mic1 = root["data/mic_0"][:], root["data/mic_1"][:]
    for k in range(len(index)):
        np.testing.assert_array_equal(contact[index[k] : index[k] + 800], mic0[k])
        np.testing.assert_array_equal(environment[index[k] : index[k] + 800], mic1[k])
    ends = root["audio/episode_ends"][:]
    assert ends[-1] == len(contact) == len(environment)
    assert root["audio"].attrs["sample_rate_hz"] == 48000
    assert root["audio"].attrs["audio_video_offset_s"] == LATENCY_S
    # each episode's continuous audio starts at its first block: the recording's samples
    first = gen.episodes[1]
    s0 = int(expected_starts(gen, first)[0])
    np.testing.assert_array_equal(
        contact[ends[0] : ends[0] + 5000], truth_audio(gen, s0, s0 + 5000)[:, 0]
    )
    assert index[gen.episodes[0].n_frames] == ends[0]


def test_poses_equal_the_plan(gen: Generated, exported):
    _, root = exported
    base = 0
    for ep in gen.episodes:
        p = gen.poses[ep.episode_id]
        sl = slice(base, base + ep.n_frames)
        np.testing.assert_allclose(root["data/robot0_eef_pos"][sl], p.pose[:, :3], rtol=1e-6)
        np.testing.assert_allclose(
            root["data/robot0_eef_rot_axis_angle"][sl], p.pose[:, 3:], rtol=1e-6
        )
        np.testing.assert_allclose(
            root["data/robot0_gripper_width"][sl][:, 0], p.gripper_width_m, rtol=1e-6
        )
        np.testing.assert_allclose(
            root["data/robot0_demo_start_pose"][sl],
            np.tile(p.demo_start_pose, (ep.n_frames, 1)),
            rtol=1e-6,
        )
        np.testing.assert_allclose(
            root["data/robot0_demo_end_pose"][sl],
            np.tile(p.demo_end_pose, (ep.n_frames, 1)),
            rtol=1e-6,
        )
        base += ep.n_frames


def test_the_zip_is_stored_and_its_codec_config_has_only_umis_keys(gen: Generated, exported):
    out, root = exported
    if out.is_dir():
        meta = json.loads((out / "data/camera0_rgb/.zarray").read_text())
    else:
        with zipfile.ZipFile(out) as zf:
            assert {i.compress_type for i in zf.infolist()} == {zipfile.ZIP_STORED}
            meta = json.loads(zf.read("data/camera0_rgb/.zarray"))
    assert meta["zarr_format"] == 2
    compressor = meta["compressor"]
    assert set(compressor) == {"id", *UMI_KEYS[compressor["id"]]}
    if CODEC_OF[out.name] == "jpeg":
        assert compressor["id"] == "imagecodecs_jpeg"
        assert compressor["level"] == 97 and compressor["subsampling"] == "444"
        assert compressor["tables"] is None and compressor["header"] is None
    else:
        assert compressor["id"] == "imagecodecs_jpegxl"
        assert compressor["level"] == 99 and compressor["lossless"] is False
    details = dict(root.attrs)["maniwav_export"]["format_details"]
    assert details["camera_codec"] == compressor


def test_the_default_camera_codec_is_jpeg_444_at_quality_97():
    assert ExportConfig().umi_zarr.camera_codec == "jpeg"
    assert ExportConfig().umi_zarr.camera_jpeg_quality == 97
    with pytest.raises(Exception, match="camera_codec must be one of jpeg, jpegxl"):
        ExportConfig(umi_zarr=UmiZarrConfig(camera_codec="png")).check()
    with pytest.raises(Exception, match="camera_jpeg_quality"):
        ExportConfig(umi_zarr=UmiZarrConfig(camera_jpeg_quality=0)).check()


def test_jpeg_codec_round_trip_and_config_compatibility():
    codec = Jpeg(level=97, subsampling="444")
    config = codec.get_config()
    assert list(config) == ["id", *UMI_JPEG_KEYS]
    rebuilt = numcodecs.get_codec(dict(config))
    assert isinstance(rebuilt, Jpeg) and rebuilt.get_config() == config
    # a config written by today's imagecodecs class (extra keys, unset) still opens
    newer = {**config, "lossless": None, "predictor": None, "squeeze": None}
    assert isinstance(numcodecs.get_codec(newer), Jpeg)
    with pytest.raises(TypeError):
        Jpeg(level=97, bogus=1)
    with pytest.raises(TypeError):
        Jpeg(lossless=True)
    img = reference_square(SPEC, 10)
    blob = codec.encode(img[None])
    decoded = codec.decode(blob)
    assert decoded.shape == (224, 224, 3)
    assert 35 < psnr_db(decoded, img) < 80  # lossy
    out = np.zeros((1, 224, 224, 3), np.uint8)  # zarr 2 decodes a whole chunk into ``out``
    codec.decode(blob, out=out)
    np.testing.assert_array_equal(out[0], decoded)


def test_codec_round_trip_and_config_compatibility():
    codec = JpegXl(level=99, effort=3, numthreads=1)
    config = codec.get_config()
    assert list(config) == ["id", *UMI_JPEGXL_KEYS]
    # what UMI's class would be built from: only its keys
    rebuilt = numcodecs.get_codec(dict(config))
    assert isinstance(rebuilt, JpegXl) and rebuilt.get_config() == config
    # a config written by newer imagecodecs (extra keys) still opens
    assert isinstance(
        numcodecs.get_codec({**config, "bitspersample": None, "squeeze": None}), JpegXl
    )
    with pytest.raises(TypeError):
        JpegXl(level=99, bogus=1)
    img = reference_square(SPEC, 10)
    decoded = codec.decode(codec.encode(img[None]))
    assert decoded.shape == (224, 224, 3)
    assert 35 < psnr_db(decoded, img) < 80  # lossy, as UMI's level 99
    assert JpegXl().lossless is False and JpegXl(lossless=True).lossless is True


def test_without_poses_the_export_says_so_and_writes_no_robot_arrays(tmp_path: Path):
    gen = make_workspace(tmp_path, frames=((10, 40),), with_poses=False)
    out = tmp_path / "nopose.zarr"
    summary = export_workspace(
        gen.root, "umi-zarr", out, latency=0.0, config=ExportConfig(samples_per_block=1024)
    )
    assert not summary.has_poses
    assert any("no poses" in w for w in summary.warnings)
    root = zarr.open_group(out, mode="r")
    assert not [k for k in root["data"].array_keys() if k.startswith("robot0_")]
    assert root["data/mic_0"].shape == (30, 1024)
    # no latency: block 0 starts at frame 10's own time
    s0 = round((gen.truth.frame_time_s[10] - gen.truth.audio_start_s) * 48000)
    np.testing.assert_array_equal(root["data/mic_0"][0], truth_audio(gen, s0, s0 + 1024)[:, 0])
    with pytest.raises(ExportError, match="no poses"):
        export_workspace(gen.root, "umi-zarr", tmp_path / "x.zarr", require_poses=True)
    assert not (tmp_path / "x.zarr").exists()


def test_umis_pinned_zarr_2_16_stack_reads_the_zip(gen: Generated, exported, tmp_path: Path):
    """Set MANIWAV_ZARR2_PYTHON to an interpreter with zarr 2.16, numcodecs 0.11 and
    imagecodecs 2023.9.18 (UMI's pins) to run this; it is skipped otherwise."""
    import os
    import subprocess

    python = os.environ.get("MANIWAV_ZARR2_PYTHON")
    if not python:
        pytest.skip("MANIWAV_ZARR2_PYTHON (a python with zarr 2.16) is not set")
    out, root = exported
    frames = tmp_path / "camera0_rgb.npy"
    reader = Path(__file__).with_name("_umi_zarr2_reader.py")
    proc = subprocess.run(
        [python, str(reader), str(out), str(frames)], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["episode_ends"] == list(root["meta/episode_ends"][:])
    assert report["arrays"]["camera0_rgb"] == [[len(frames_of(gen)), 224, 224, 3], "uint8"]
    compressor = report["compressor"]
    assert compressor["id"] == f"imagecodecs_{CODEC_OF[out.name]}"
    assert set(compressor) == {"id", *UMI_KEYS[compressor["id"]]}
    images = np.load(frames)
    ours = root["data/camera0_rgb"]
    for k, index in enumerate(frames_of(gen)):
        if k % 37 == 0:  # another libjxl/libjpeg decodes a little differently
            assert psnr_db(images[k], reference_square(SPEC, index)) > 35
            assert psnr_db(images[k], ours[k]) > 45


def frames_of(gen: Generated) -> list[int]:
    return [i for ep in gen.episodes for i in range(ep.start_frame, ep.stop_frame)]
