"""Run by tests/test_export_umi_zarr.py under UMI's pinned stack (zarr 2.16, numcodecs 0.11,
imagecodecs 2023.9.18): read a umi-zarr export as UMI's ``ReplayBuffer.copy_from_store``
does, with JpegXl and Jpeg classes whose constructors take only UMI's keys (an unknown key
in the codec config would raise TypeError here) and decode as UMI's do. Prints a JSON report; saves camera0_rgb as .npy.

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


def protective_squeeze(x):
    """UMI's helper: squeeze leading dims of one image, keep (-1, H, W, C) for several."""
    img_shape = x.shape[-3:]
    if len(x.shape) > 3:
        n_imgs = np.prod(x.shape[:-3])
        if n_imgs > 1:
            img_shape = (-1, *img_shape)
    return x.reshape(img_shape)


class Jpeg(Codec):
    """UMI's vendored ``Jpeg`` class: its constructor keys and its decode call."""

    codec_id = "imagecodecs_jpeg"

    def __init__(
        self,
        bitspersample=None,
        tables=None,
        header=None,
        colorspace_data=None,
        colorspace_jpeg=None,
        level=None,
        subsampling=None,
        optimize=None,
        smoothing=None,
    ):
        self.tables, self.header, self.bitspersample = tables, header, bitspersample
        self.colorspace_data, self.colorspace_jpeg = colorspace_data, colorspace_jpeg
        self.level, self.subsampling = level, subsampling
        self.optimize, self.smoothing = optimize, smoothing

    def encode(self, buf):
        buf = protective_squeeze(np.asarray(buf))
        return imagecodecs.jpeg_encode(buf, level=self.level, subsampling=self.subsampling)

    def decode(self, buf, out=None):
        out_shape = None
        if out is not None:
            out_shape = out.shape
            out = protective_squeeze(out)
        img = imagecodecs.jpeg_decode(
            buf,
            bitspersample=self.bitspersample,
            tables=self.tables,
            header=self.header,
            colorspace=self.colorspace_jpeg,
            outcolorspace=self.colorspace_data,
            out=out,
        )
        if out_shape is not None:
            img = img.reshape(out_shape)
        return img


def main():
    numcodecs.register_codec(JpegXl)
    numcodecs.register_codec(Jpeg)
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
