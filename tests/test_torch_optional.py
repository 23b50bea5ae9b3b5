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
        "import maniwav_data, maniwav_data.export, maniwav_data.augment, maniwav_data.media.features\n"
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


def test_training_processes_do_not_load_the_export_stage(tmp_path) -> None:
    """Importing the adapter and reading samples (every feature kind) loads neither the
    export stage nor pandas/pyarrow: training processes and DataLoader workers stay small
    and start fast."""
    import pytest

    pytest.importorskip("torch")
    from maniwav_data.torch.demo import TrainingExportSpec, write_training_export

    export = write_training_export(tmp_path, TrainingExportSpec(n_demos=1, duration_s=2.0))
    code = (
        "import sys\n"
        "import maniwav_data.torch as mt\n"
        "before = {m for m in ('pandas', 'pyarrow', 'maniwav_data.export') if m in sys.modules}\n"
        f"path = {str(export)!r}\n"
        "for kind in ('ast', 'log_mel', 'raw'):\n"
        "    ds = mt.ManiwavDataset(path, mt.DatasetConfig(audio_features=kind))\n"
        "    ds[len(ds) - 1]\n"
        "    ds.get_normalizer()\n"
        "after = {m for m in ('pandas', 'pyarrow', 'maniwav_data.export') if m in sys.modules}\n"
        "print(sorted(before), sorted(after))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[] []"
