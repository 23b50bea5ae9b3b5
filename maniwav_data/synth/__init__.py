"""Synthetic GoPro-like test media with exactly known content.

Used by the demo, by every stage's tests and by the benchmarks. One MP4 holds what a GoPro
with a contact mic writes: H.264/HEVC video (59.94 fps, time base 1/60000, frame ``i`` at
pts ``1001 * i`` plus the video's start), AAC or PCM stereo audio (left = contact mic,
right = environment mic), a ``gpmd`` telemetry track (handler "GoPro MET", GPMF KLV with
ACCL/GYRO at 199.8 Hz, one payload per 1.001 s), a ``tmcd`` timecode track ("GoPro TCD"),
container tags ``camera_model``/``camera_serial``/``firmware`` and ``creation_time``, and
``moov/udta`` boxes ``FIRM`` and ``GPMF`` (``CASN`` serial, ``MINF`` model, ``FMWR``
firmware).
:class:`RecordingTruth` says exactly what was written.

Timestamps, and how a reader must compute them (PyAV / FFmpeg, which apply the edit lists):

- **Video clock**: 0 at the first video frame, ``t = (pts - video.start_time) * time_base``.
  ``video.start_time`` is the smallest presentation pts (B-frame files have
  ``dts < pts``; the edit list removes the composition delay, so the first frame still
  presents at ``video.start_time``). When the audio starts before the video
  (``audio_offset_s < 0``) the video track is delayed by an empty edit, so
  ``video.start_time > 0`` (e.g. 3000 for -0.05 s): never assume it is 0.
- **Audio start**: ``audio_start_s = audio.start_time * audio.time_base -
  video.start_time * video.time_base``, which equals the pts of the first *decoded* audio
  frame minus the first video frame's. Do not use the first audio *packet's* pts: for AAC
  it is the encoder's priming packet, 1024 samples earlier, which the decoder drops
  (``skip_samples`` from the edit list). Decoded sample 0 is then exactly ``audio_clean[0]``
  at ``audio_start_s`` on the video clock, exact to the sample for any offset, both signs,
  AAC and PCM. AAC decoding yields up to 1023 extra trailing samples (encoder padding;
  FFmpeg does not trim the end): use the first ``n_audio_samples``.
- **IMU**: the gpmd track starts with the video; payload ``k`` covers ``[k, k+1) x 1.001 s``
  of the video clock (the last ends with the last frame) and holds the samples measured in
  that window (``TSMP`` = total samples so far, ``STMP`` = microseconds since the first
  IMU sample). The first sample is at ``imu_offset_s``; as on a GoPro the offset is only
  implicit in the sample counts (gpmf-parser's ``GetGPMFSampleRate`` estimates it to about
  one sample period). ``RecordingTruth.imu_time_s`` holds the exact times. The reference
  parser ``py_gpmf_parser`` reads the ACCL/GYRO values bit-exactly; its payload times are
  movie times (subtract the video start when the video is delayed), and its
  ``GoProTelemetryExtractor`` adds the estimated start offset on top of the payload times.

How the file is made exact: all tracks are muxed from their own time 0, then the movie
timescale is set to ``lcm(video, audio)`` ticks (240000) and an empty edit of the exact delay
is inserted in front of each later-starting track's edit list (FFmpeg alone can express
either a start delay or AAC priming skip, not both, and rounds edits to 1 ms by default).

Timecode: the ``timecode`` tag reads back unchanged from ``stream.metadata["timecode"]`` on
both the video stream and the tmcd data stream, for ``"11:12:47:22"`` and drop-frame
``"11:12:47;22"``. Chapters carry the timecode of their first frame.

Chapters (:func:`write_chaptered_recording`): every chapter is its own encode (so it starts
at a keyframe), starts at a multiple of 5 frames (whole audio samples at 59.94 fps / 48 kHz)
and has the same audio/IMU offsets on its own video clock; its audio is the next slice of
one continuous signal, so decoded chapters concatenate to ``audio_clean`` (bit-exact for
PCM). The joined truth is on the first chapter's clock; ``truth.chapters`` has one truth per
file.

Frames carry a 20-bit frame-number barcode readable with :func:`read_frame_index` (also
after a centre crop resized to 224x224); :func:`expected_frame` gives the exact picture.

Module map: ``spec`` (specs, truth, exact timing, timecodes), ``motion`` (camera motion
shared by video and IMU), ``video`` (rendering, barcode), ``audio`` (PCM synthesis,
defects), ``gpmf_writer`` (KLV encoder), ``mp4edit`` (edit-list/udta patching),
``recording`` (muxing, chapters, SD cards), ``umi`` (UMI sessions, plans, hostile pickle).
"""

from maniwav_data.synth.gpmf_writer import ACCL_SCALE, GYRO_SCALE
from maniwav_data.synth.recording import (
    chapter_unit_frames,
    gopro_name,
    gpmf_payloads,
    write_chaptered_recording,
    write_gopro_sd_card,
    write_recording,
)
from maniwav_data.synth.spec import (
    DEFAULT_CREATION_TIME,
    KNOWN_DEFECTS,
    RecordingSpec,
    RecordingTruth,
    Tap,
)
from maniwav_data.synth.umi import (
    UmiSessionTruth,
    hostile_pickle_marker,
    umi_start_datetime,
    write_hostile_pickle,
    write_umi_session,
)
from maniwav_data.synth.video import exact_square_rgb, expected_frame, read_frame_index

__all__ = [
    "ACCL_SCALE",
    "DEFAULT_CREATION_TIME",
    "GYRO_SCALE",
    "KNOWN_DEFECTS",
    "RecordingSpec",
    "RecordingTruth",
    "Tap",
    "UmiSessionTruth",
    "chapter_unit_frames",
    "exact_square_rgb",
    "expected_frame",
    "gopro_name",
    "gpmf_payloads",
    "hostile_pickle_marker",
    "read_frame_index",
    "umi_start_datetime",
    "write_chaptered_recording",
    "write_gopro_sd_card",
    "write_hostile_pickle",
    "write_recording",
    "write_umi_session",
]
