"""Live camera frames to the training image size: the export's crop and resize.

A frame is centre-cropped to a square and area-resized with the same FFmpeg filter chain
the export runs (:func:`maniwav_data.media.frames.link_request_filters`). A PyAV
``VideoFrame`` in the camera's own pixel format (a capture card's or a GoPro's YUV 4:2:0)
goes through exactly the export's path, so its pixels equal the export's before the
export's JPEG; an RGB array is scaled in RGB. PyAV is imported on first use only.
"""

from __future__ import annotations

import threading
from fractions import Fraction
from typing import Any

import numpy as np

from maniwav_data.errors import ConfigError

_graphs: dict[tuple[int, int, str, int], Any] = {}
_lock = threading.Lock()


def _graph(width: int, height: int, pix_fmt: str, size: int) -> Any:
    import av

    from maniwav_data.media.frames import FrameRequest, link_request_filters

    graph = av.filter.Graph()
    graph.threads = 1
    src = graph.add_buffer(
        width=width, height=height, format=pix_fmt, time_base=Fraction(1, 1_000_000)
    )
    request = FrameRequest(size=(size, size), center_crop_square=True)
    link_request_filters(graph, src, width, height, request)
    graph.configure()
    return graph


def square_resize(image: Any, size: int) -> np.ndarray:
    """``(size, size, 3) uint8`` RGB of a frame: an ``(H, W, 3) uint8`` RGB array or a PyAV
    ``VideoFrame``, centre square cropped and area-resized as the export does.

    Raises:
        ConfigError: an image that is neither.
    """
    import av

    if isinstance(image, np.ndarray):
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise ConfigError(
                f"a camera frame must be (H, W, 3) uint8 RGB, got {image.shape} {image.dtype}"
            )
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
    elif isinstance(image, av.VideoFrame):
        frame = image
    else:
        raise ConfigError(f"a camera frame must be an RGB array or a VideoFrame, got {type(image)}")
    key = (frame.width, frame.height, frame.format.name, size)
    with _lock:  # a graph holds one frame at a time
        graph = _graphs.get(key)
        if graph is None:
            graph = _graphs[key] = _graph(*key)
        graph.push(frame)
        return np.asarray(graph.pull().to_ndarray())
