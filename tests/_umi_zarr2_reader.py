"""Run by tests/test_export_umi_zarr.py under UMI's pinned stack (zarr 2.16, numcodecs 0.11,
imagecodecs 2023.9.18): read a umi-zarr export as UMI's ``ReplayBuffer.copy_from_store``
does, with a JpegXl class whose constructor takes only UMI's keys (an unknown key in the
codec config would raise TypeError here). Prints a JSON report; saves camera0_rgb as .npy.

    python _umi_zarr2_reader.py EXPORT.zarr.zip FRAMES.npy
"""

import json
import sys

import imagecodecs
import numcodecs
import numpy as np
import zarr
from numcodecs.abc import Codec


class JpegXl(Codec):
    """The constructor signature of UMI's vendored class (its only compatibility contract)."""

    codec_id = "imagecodecs_jpegxl"

    def __init__(
        self,
        level=None,
        effort=None,
        distance=None,
        lossless=None,
        decodingspeed=None,
        photometric=None,
        planar=None,
        usecontainer=None,
        index=None,
        keeporientation=None,
        numthreads=None,
    ):
        self.level, self.effort, self.distance = level, effort, distance
        self.lossless = bool(lossless)
        self.decodingspeed, self.photometric, self.planar = decodingspeed, photometric, planar
        self.usecontainer, self.index = usecontainer, index
        self.keeporientation, self.numthreads = keeporientation, numthreads

    def encode(self, buf):
        image = np.asarray(buf)
        return imagecodecs.jpegxl_encode(image.reshape(image.shape[-3:]), level=self.level)

    def decode(self, buf, out=None):
        return imagecodecs.jpegxl_decode(
            buf,
            index=self.index,
            keeporientation=self.keeporientation,
            numthreads=self.numthreads,
            out=out,
        )


def main():
    numcodecs.register_codec(JpegXl)
    path, frames_out = sys.argv[1], sys.argv[2]
    src = zarr.ZipStore(path, mode="r") if path.endswith(".zip") else zarr.DirectoryStore(path)
    root = zarr.group(src)
    mem = zarr.MemoryStore()
    zarr.copy_store(source=src, dest=mem, source_path="/meta", dest_path="/meta")
    dst = zarr.group(mem)
    data = dst.require_group("data")
    for key, arr in root["data"].items():
        zarr.copy(
            source=arr,
            dest=data,
            name=key,
            chunks=arr.chunks,
            compressor=arr.compressor,
            if_exists="replace",
        )
    ends = dst["meta/episode_ends"][:]
    report = {"episode_ends": ends.tolist(), "arrays": {}}
    for key, arr in dst["data"].items():
        assert arr.shape[0] == ends[-1], key  # ReplayBuffer's own check
        report["arrays"][key] = [list(arr.shape), str(arr.dtype)]
    np.save(frames_out, dst["data/camera0_rgb"][:])
    report["compressor"] = dst["data/camera0_rgb"].compressor.get_config()
    print(json.dumps(report))


if __name__ == "__main__":
    main()
