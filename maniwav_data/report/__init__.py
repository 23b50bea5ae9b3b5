"""``maniwav report``: a spectrogram and data-quality report of a workspace.

:func:`build_report` writes ``report.json`` (``schemas/report.schema.json``) and, for
HTML, ``index.html`` with episode pages, into one folder (default ``WORKSPACE/report``).
Modules, one step each:

* :mod:`.build`: :func:`build_report`, the run from workspace to report folder;
* :mod:`.passes`: the recording and episode passes through one executor;
* :mod:`.stats`: :func:`recording_stats`, the pure task per recording;
* :mod:`.episode`: :func:`episode_task`, the pure task per episode (measure, draw);
* :mod:`.checks`: the checks, their thresholds and findings;
* :mod:`.document`, :mod:`.calibration`, :mod:`.tags`, :mod:`.augmentation`: the
  sections of ``report.json``;
* :mod:`.html`, :mod:`.figures`, :mod:`.words`: the pages, their images and wording.

Example::

    from maniwav_data.report import build_report
    summary = build_report("./ws")
    print(summary.counts, summary.html_path)
"""

from __future__ import annotations

from maniwav_data.config.report import ReportConfig

from .build import ReportSummary, build_report
from .checks import CHECKS, CheckConfig, Finding
from .episode import episode_task
from .stats import recording_stats

__all__ = [
    "CHECKS",
    "CheckConfig",
    "Finding",
    "ReportConfig",
    "ReportSummary",
    "build_report",
    "episode_task",
    "recording_stats",
]
