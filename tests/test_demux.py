"""maniwav_data/media/demux.py: a pass over one track of a real GoPro file reads that track's
bytes, not the video's, and gets the same packets and the same decoded audio."""

from __future__ import annotations

import io
from pathlib import Path

import av
import numpy as np
import pytest

from maniwav_data.media.audio import AudioDecoder
from maniwav_data.media.demux import _DISCARD_ALL, reading_only

pytestmark = pytest.mark.skipif(_DISCARD_ALL is None, reason="PyAV without Stream.discard")


class CountingFile(io.RawIOBase):
    """A read-only file that counts the bytes PyAV reads through it."""

    def __init__(self, path: Path) -> None:
        self._fh = path.open("rb")
        self.bytes_read = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:  # type: ignore[no-untyped-def]
        n = self._fh.readinto(buffer)
        self.bytes_read += n or 0
        return n

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        return self._fh.seek(offset, whence)

    def tell(self) -> int:
        return self._fh.tell()

    def close(self) -> None:
        self._fh.close()
        super().close()


def _gpmd_packets(path: Path, only: bool) -> tuple[list[tuple[bytes, int | None]], int]:
    counting = CountingFile(path)
    with av.open(counting, mode="r", metadata_errors="replace") as container:
        gpmd = next(s for s in container.streams if s.type == "data")
        before = [s.discard for s in container.streams]
        if only:
            with reading_only(container, gpmd):
                packets = [(bytes(p), p.pts) for p in container.demux(gpmd) if p.size]
        else:
            packets = [(bytes(p), p.pts) for p in container.demux(gpmd) if p.size]
        assert [s.discard for s in container.streams] == before  # restored
    return packets, counting.bytes_read


@pytest.mark.parametrize("name", ["hero7.mp4", "max-heromode.mp4"])
def test_the_telemetry_pass_reads_its_own_bytes_and_the_same_packets(gopro_dir: Path, name: str):
    path = gopro_dir / name
    everything, read_all = _gpmd_packets(path, only=False)
    alone, read_alone = _gpmd_packets(path, only=True)
    assert alone == everything and len(alone) > 0
    size = path.stat().st_size
    assert read_all >= 0.9 * size  # PyAV's demux reads the video to drop it
    assert read_alone < 0.25 * size, (read_alone, size)


@pytest.mark.parametrize("name", ["hero7.mp4", "max-heromode.mp4"])
def test_audio_decoded_with_the_other_tracks_skipped_is_unchanged(gopro_dir: Path, name: str):
    path = gopro_dir / name
    with av.open(str(path), mode="r", metadata_errors="replace") as container:
        stream = container.streams.audio[0]
        # every packet of every track read, as PyAV does by itself; planar float AAC
        frames = [f.to_ndarray().T for f in container.decode(stream)]
    plain = np.concatenate(frames)
    with AudioDecoder(path, 0.0) as decoder:
        blocks = np.concatenate(list(decoder.blocks()))
    timing = decoder.timing
    assert timing.gaps_filled_samples == timing.overlap_trimmed_samples == 0
    assert blocks.shape == plain.shape and np.array_equal(blocks, plain.astype(np.float32))
