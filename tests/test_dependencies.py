"""The test set-up tests what users install.

* ``pip install .[test]`` must resolve every runtime dependency to the version plain
  ``pip install .`` gives: an extra that pins one lower (audiomentations: soxr<1; botocore
  via s3fs/moto: python-dateutil<3) would make the suite test other versions than users
  run. Resolving needs the package index: the check runs with ``MANIWAV_DEPCHECK_PYTHON``
  set to the python of an empty venv (``python -m venv /tmp/empty``), else it is skipped.
* every test reaches the real fixtures through tests/conftest.py, which honours
  ``MANIWAV_FIXTURES``; a test that builds their path itself ignores it.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import pytest
from conftest import PROJECT_ROOT


def _resolved(python: str, requirement: str, report: Path) -> dict[str, str]:
    run = subprocess.run(
        [python, "-m", "pip", "install", "-q", "--dry-run", "--report", str(report), requirement],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    doc = json.loads(report.read_text())
    return {i["metadata"]["name"].lower(): i["metadata"]["version"] for i in doc["install"]}


def test_the_test_extra_keeps_every_runtime_dependency_at_its_version(tmp_path: Path) -> None:
    python = os.environ.get("MANIWAV_DEPCHECK_PYTHON")
    if not python:
        pytest.skip("MANIWAV_DEPCHECK_PYTHON (the python of an empty venv) is not set")
    runtime = _resolved(python, str(PROJECT_ROOT), tmp_path / "runtime.json")
    with_tests = _resolved(python, f"{PROJECT_ROOT}[test]", tmp_path / "test.json")
    changed = {
        name: (version, with_tests[name])
        for name, version in runtime.items()
        if name in with_tests and with_tests[name] != version
    }
    assert changed == {}, f"[test] changes runtime dependencies: {changed}"


def test_tests_reach_the_real_fixtures_through_conftest() -> None:
    built_here = re.compile(r"""["']shared["']\s*/\s*["']fixtures["']""")
    offenders = [
        p.name
        for p in sorted((PROJECT_ROOT / "tests").glob("*.py"))
        if p.name != "conftest.py" and built_here.search(p.read_text())
    ]
    assert offenders == []
