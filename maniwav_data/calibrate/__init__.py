"""``maniwav calibrate-latency``: the audio-video latency from claps, knocks and taps.

:mod:`.latency` finds events in the audio and contacts in the video and pairs them;
:mod:`.run` calibrates each recording (a pure task) and writes ``calibration.json``;
:mod:`.result` is one recording's outcome, :mod:`.plot` draws it; :mod:`.align` aligns
two audio streams (two recordings, or two plain files) by GCC-PHAT, reading them by
windows (:mod:`.streams`). Python equivalent of the command::

    from maniwav_data import calibrate_latency
    result = calibrate_latency("./ws")

The names in ``__init__.pyi`` are imported on first use: aligning two audio files needs
neither the video decoding of :mod:`.run` nor the scipy.signal/scipy.stats of the tap
detector, and importing them would add to the memory of a long alignment.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
