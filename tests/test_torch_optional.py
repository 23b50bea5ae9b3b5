"""The core package works without torch; the adapter says how to get it."""

from __future__ import annotations

import subprocess
import sys

_BLOCK_TORCH = "import sys; sys.modules['torch'] = None\n"


def _run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _BLOCK_TORCH + code], capture_output=True, text=True, check=False
    )


def test_core_modules_import_without_torch() -> None:
    out = _run(
        "import maniwav_data, maniwav_data.export, maniwav_data.augment, maniwav_data.features\n"
        "import maniwav_cli.app\n"
        "assert sys.modules['torch'] is None\n"
        "print('ok')"
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_the_adapter_names_the_extra_to_install() -> None:
    out = _run("import maniwav_data.torch")
    assert out.returncode != 0
    assert "pip install -e '.[torch]'" in out.stderr  # the form that works (no index has it)
