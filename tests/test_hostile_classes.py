"""The hostile-input classes of issue 26 (maniwav_data/synth/hostile.py), run small: for
every class 0 internal errors, 0 hangs, 0 silently wrong outputs, peak memory under 1 GB
per input, sources unchanged. ``benchmarks/bench_fuzz.py --classes`` runs them with the
counts per class."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest
from _export_support import Generated, make_workspace

from maniwav_data import Workspace
from maniwav_data.store.episodes import write_episodes
from maniwav_data.synth import hostile


def _no_violations(cases: list[hostile.Case]) -> None:
    bad = [f"{c.name}: {c.violation}" for c in cases if c.violation]
    assert bad == [], "\n".join(bad)
    assert all(c.peak_mib < hostile.MEMORY_LIMIT_MIB for c in cases)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Generated:
    """Episodes of 1 and 2 frames."""
    return make_workspace(tmp_path_factory.mktemp("tiny"), frames=((6, 7), (20, 22)))


def test_odd_files_given_as_mp4_fail_alone_and_name_themselves(
    tiny: Generated, tmp_path: Path
) -> None:
    good = tiny.root.parent / "src" / "GX010001.MP4"
    cases = hostile.odd_sources(tmp_path, good)
    _no_violations(cases)
    by_name = {c.name: c.outcome for c in cases}
    for bad in ("fifo.MP4", "loop.MP4", "dangling.MP4", "empty.MP4", "text.MP4"):
        assert by_name[bad] == "refused", bad
    for name in ("folder.MP4", "sp ace.MP4", "ünïcode.MP4", "-dash.MP4", "semi;colon.MP4"):
        assert by_name[name] == "ok", name


def test_kill_9_of_every_export_format_then_a_rerun_equals_a_clean_export(
    tiny: Generated, tmp_path: Path
) -> None:
    cases = hostile.killed_exports(tiny.root, tmp_path, delays_s=(0.1,))
    _no_violations(cases)
    assert {c.name.split()[0] for c in cases} == set(hostile.FORMATS)


def test_0_and_1_frame_episodes_in_every_format_and_augmented(
    tiny: Generated, tmp_path: Path
) -> None:
    from maniwav_data.augment import AugmentConfig, augment_workspace
    from maniwav_data.synth.noise import write_esc50_like

    one = tmp_path / "one"
    shutil.copytree(tiny.root, one)
    esc50 = write_esc50_like(tmp_path / "esc50", clips_per_class=1)
    augment_workspace(
        one, AugmentConfig(esc50=esc50, copies=2, cache_dir=tmp_path / "cache"), workers=1
    )
    zero = tmp_path / "zero"
    shutil.copytree(tiny.root, zero)
    ws = Workspace.open(zero)
    first = ws.episodes()[0]
    empty = dataclasses.replace(
        first,
        episode_id=f"{first.episode_id}-empty",
        episode_index=len(ws.episodes()),
        start_frame=30,
        stop_frame=30,
        end_s=first.start_s,
    )
    write_episodes(ws.location, [*ws.episodes(), empty], None)
    cases = hostile.tiny_episodes(one, zero, tmp_path / "out")
    _no_violations(cases)
    outcomes = {c.name: c.outcome for c in cases}
    assert outcomes["mcap 1-frame augmented"] == outcomes["lerobot 1-frame augmented"] == "ok"
    assert all(outcomes[f"{fmt} 1-frame"] == "ok" for fmt in hostile.FORMATS)
    assert all(outcomes[f"{fmt} 0-frame"] == "refused" for fmt in hostile.FORMATS)


def test_cut_flipped_and_replaced_chunks_rezipped_are_refused_by_the_torch_loader(
    tiny: Generated, tmp_path: Path
) -> None:
    from maniwav_data.export import export_workspace

    out = tmp_path / "dataset.zarr"
    export_workspace(tiny.root, "umi-zarr", out, latency=0.0)
    cases = hostile.damaged_training_exports(out, tmp_path, max_keys=10)
    _no_violations(cases)
    assert len(cases) >= 20 and all(c.outcome == "refused" for c in cases)


def test_every_writer_on_a_full_disk(tiny: Generated, tmp_path: Path) -> None:
    from maniwav_data.synth.noise import write_esc50_like

    esc50 = write_esc50_like(tmp_path / "esc50", clips_per_class=1)
    with hostile.small_fs(tmp_path / "fs") as fs:
        if fs is None:
            pytest.skip("needs root to mount a size-limited tmpfs")
        cases = hostile.full_disk(tiny.root, fs, esc50, tmp_path / "cache", left=(0.1, 0.5))
    _no_violations(cases)
    assert len(cases) == 6 * 2 and all(c.outcome == "refused" for c in cases)
