"""Damaged MP4s whose index lies: each fails with a one-line reason, in bounded memory.

Every file is a damaged copy of a real GoPro fixture (maniwav_data.synth.broken); all go
through one ingest in a memory-capped subprocess, beside an undamaged copy that must
still be ingested.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

from _bounded import run_cli

from maniwav_data.synth import broken
from maniwav_data.synth.mp4edit import Box

_STBL = (b"mdia", b"minf", b"stbl")
# recording name -> part of the reason its failure must give
EXPECTED = {
    "truncated_mdat": "truncated: 322 of 352 video frames and 503 of 550 audio packets",
    "audio_jump_10s": "audio timestamps jump 10.000 s",
    "audio_jump_1h": "audio timestamps jump 3600.000 s",
    "audio_timescale_0": "audio track's mdhd timescale is 0",
    "ctts_huge_run": "ctts box lists 2147483647 samples but the track has 352",
    "ctts_huge_count": "not a readable media file",  # FFmpeg refuses it before we look
    "stsz_huge_count": "not a readable media file",
    "unknown_codec": "video track has no known codec (corrupt sample description)",
}


def _make(src: Path, folder: Path) -> None:
    def at(name: str) -> Path:
        return folder / f"{name}.mp4"

    broken.truncated_mdat(src, at("truncated_mdat"), 0.1)
    broken.audio_timestamp_jump(src, at("audio_jump_10s"), 10.0)
    broken.audio_timestamp_jump(src, at("audio_jump_1h"), 3600.0)
    broken.patch_track_box(
        src, at("audio_timescale_0"), b"soun", (b"mdia", b"mdhd"), 12, b"\0\0\0\0"
    )
    run = Box(b"ctts", struct.pack(">IIIi", 0, 1, 0x7FFFFFFF, 0))
    broken.add_track_box(src, at("ctts_huge_run"), b"vide", run)
    count = Box(b"ctts", struct.pack(">IIIi", 0, 0xFFFFFFF0, 352, 0))
    broken.add_track_box(src, at("ctts_huge_count"), b"vide", count)
    broken.patch_track_box(
        src, at("stsz_huge_count"), b"vide", (*_STBL, b"stsz"), 8, b"\xff\xff\xff\xf0"
    )
    stsd = (*_STBL, b"stsd")  # the sample entry's format: avc1 -> zzzz
    broken.patch_track_box(src, at("unknown_codec"), b"vide", stsd, 12, b"zzzz")
    # a faststart copy whose data is all there is a good file
    broken.rewrite_moov(src, at("faststart_whole"), faststart=True)


def test_damaged_index_files_fail_alone_with_their_reason_in_bounded_memory(
    gopro_dir: Path, tmp_path: Path
):
    src = tmp_path / "src"
    src.mkdir()
    _make(gopro_dir / "hero7.mp4", src)
    os.mkfifo(src / "GX019999.MP4")  # a FIFO named like a recording: opening it would block
    before = {p.name: p.stat().st_mtime_ns for p in src.iterdir()}
    result = run_cli("ingest", str(src), "-o", str(tmp_path / "ws"), "-q", "-j", "1")
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr and "unexpected" not in result.stderr
    manifest = json.loads((tmp_path / "ws" / "manifest.json").read_text())
    records = {r["recording_id"].removeprefix("src-"): r for r in manifest["recordings"]}
    assert records["faststart_whole"]["status"] == "ok"
    assert records["faststart_whole"]["audio"]["n_samples"] == 563_200
    for name, reason in EXPECTED.items():
        assert records[name]["status"] == "failed", name
        assert records[name]["error"].startswith(str(src / f"{name}.mp4") + ": ")
        assert reason in records[name]["error"], records[name]["error"]
    assert manifest["errors"] == [f"{src / 'GX019999.MP4'}: {broken_fifo_message()}"]
    assert any("GX019999.MP4" in line and "skipped" in line for line in result.stderr.splitlines())
    assert {p.name: p.stat().st_mtime_ns for p in src.iterdir()} == before


def broken_fifo_message() -> str:
    from maniwav_data.store.listing import NOT_REGULAR

    return NOT_REGULAR


def test_a_fifo_given_by_name_is_refused_without_opening_it(tmp_path: Path):
    fifo = tmp_path / "GX010001.MP4"
    os.mkfifo(fifo)
    result = run_cli("ingest", str(fifo), "-o", str(tmp_path / "ws"), "-q", timeout_s=60)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == f"ERROR: {fifo}: {broken_fifo_message()}"


def test_short_audio_dropouts_are_still_filled_and_counted(gopro_dir: Path, tmp_path: Path):
    from maniwav_data import Workspace, ingest

    src = tmp_path / "src"
    broken.audio_timestamp_jump(gopro_dir / "hero7.mp4", src / "dropout.mp4", 0.1)
    summary = ingest([src], tmp_path / "ws", workers=1)
    assert not summary.failed
    audio = Workspace.open(tmp_path / "ws").manifest["recordings"][0]["audio"]
    assert audio["gaps_filled_samples"] == 4800  # 0.1 s at 48 kHz, reported, not hidden


def test_a_flipped_bit_in_one_gpmf_payload_keeps_the_recording_and_says_so(
    gopro_dir: Path, tmp_path: Path
):
    from maniwav_data import Workspace, ingest

    src = tmp_path / "src"
    broken.flip_packet_bit(gopro_dir / "hero7.mp4", src / "flip.mp4", "GoPro MET", 5, 0, 7)
    summary = ingest([src], tmp_path / "ws", workers=1)
    assert not summary.failed
    ((rec_id, note),) = summary.warnings
    assert rec_id == "src-flip"
    assert note.startswith("flip.mp4: gpmd payload 5 at 5.005 s dropped: invalid GPMF key")
    record = Workspace.open(tmp_path / "ws").manifest["recordings"][0]
    assert record["status"] == "ok" and record["warnings"] == [note]
    assert record["audio"]["n_samples"] == 563_200 and record["video"]["frame_count"] == 352
    assert record["imu"]["ACCL"]["count"] == 2175 - 201  # payload 5 held 201 of 2175


def test_a_tag_that_is_not_utf8_does_not_make_the_file_unreadable(gopro_dir: Path, tmp_path: Path):
    from maniwav_data import ingest

    # the video track's handler name (hdlr after 24 bytes) with a bit error: not UTF-8
    src = tmp_path / "src"
    broken.patch_track_box(
        gopro_dir / "hero7.mp4", src / "tag.mp4", b"vide", (b"mdia", b"hdlr"), 24, b"\xe1\x28"
    )
    summary = ingest([src], tmp_path / "ws", workers=1)
    assert not summary.failed and summary.ingested == ("src-tag",)


def test_audio_stamped_early_is_trimmed_and_counted(gopro_dir: Path, tmp_path: Path):
    from maniwav_data import Workspace, ingest

    src = tmp_path / "src"
    broken.audio_timestamp_jump(gopro_dir / "hero7.mp4", src / "early.mp4", -0.01)
    assert not ingest([src], tmp_path / "ws", workers=1).failed
    audio = Workspace.open(tmp_path / "ws").manifest["recordings"][0]["audio"]
    assert audio["overlap_trimmed_samples"] == 480  # 10 ms at 48 kHz
    assert audio["n_samples"] == 563_200 - 480


def test_a_damaged_gpmf_sample_table_is_named_not_a_file_without_telemetry(
    gopro_dir: Path, tmp_path: Path
):
    from maniwav_data import Workspace, ingest

    src = tmp_path / "src"
    # stsz's constant sample size (0: sizes listed per sample) set larger than the file:
    # FFmpeg then returns no packet of the track, as if the camera had written none
    broken.patch_track_box(
        gopro_dir / "hero7.mp4", src / "stsz.mp4", b"meta", (*_STBL, b"stsz"), 4, b"\x80\0\0\0"
    )
    summary = ingest([src], tmp_path / "ws", workers=1)
    assert not summary.failed
    ((rec_id, note),) = summary.warnings
    assert (rec_id, note) == (
        "src-stsz",
        "stsz.mp4: gpmd track lists 11 payloads but 0 could be read (damaged sample table?): "
        "11 payloads dropped",
    )
    record = Workspace.open(tmp_path / "ws").manifest["recordings"][0]
    assert record["warnings"] == [note] and not record["imu"]


def test_a_symlink_loop_or_a_link_to_nowhere_named_as_a_source_says_so(tmp_path: Path):
    from maniwav_data import ingest
    from maniwav_data.errors import InputError

    loop, dangling = tmp_path / "loop.MP4", tmp_path / "dangling.MP4"
    loop.symlink_to(loop)
    dangling.symlink_to(tmp_path / "gone.MP4")
    for path, reason in (
        (loop, "a symbolic link loop"),
        (dangling, f"a symbolic link to {tmp_path / 'gone.MP4'}, which does not exist"),
        (tmp_path / "missing.MP4", "no such file or folder"),
    ):
        try:
            ingest([path], tmp_path / "ws", workers=1)
        except InputError as err:
            assert err.one_line() == f"{path}: {reason}"
        else:
            raise AssertionError(f"{path} was not refused")
