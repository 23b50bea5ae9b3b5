"""Offline augmentation of a generated, ingested recording: layout, worker independence,
exact rebuild from provenance, alignment of the variants, failures, and the CLI."""

from __future__ import annotations

import hashlib
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import zarr
from maniwav_cli.app import main

from maniwav_data import Workspace, ingest
from maniwav_data.augment import (
    AugmentConfig,
    BaselineConfig,
    Esc50FilterConfig,
    MixConfig,
    augment_workspace,
    mask_below_hz,
    read_augmented,
    read_provenance,
    read_run,
    rebuild_variant,
    rms,
)
from maniwav_data.errors import ConfigError, WorkspaceError
from maniwav_data.store.episodes import Episode, write_episodes
from maniwav_data.synth import RecordingSpec, Tap, write_recording


def _tree_digest(path: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(p for p in path.rglob("*") if p.is_file()):
        h.update(f.relative_to(path).as_posix().encode() + f.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def base_ws(tmp_path_factory) -> Path:
    """A workspace of one generated 4 s recording (48 kHz stereo, taps) split into 3 episodes."""
    root = tmp_path_factory.mktemp("augment")
    spec = RecordingSpec(duration_s=4.0, taps=(Tap(0.6), Tap(1.7), Tap(3.1)), seed=4)
    write_recording(root / "src" / "demo.mp4", spec)
    summary = ingest([root / "src"], root / "ws", workers=1)
    assert not summary.failed
    ws = Workspace.open(root / "ws")
    rec = ws.recordings()[0]
    times = ws.frame_times_s(rec.recording_id)
    frame_s = float(1 / rec.frame_rate)
    bounds = [(0, 70), (70, 150), (150, rec.n_frames)]
    episodes = []
    for i, (f0, f1) in enumerate(bounds):
        start_s, end_s = float(times[f0]), float(times[f1 - 1]) + frame_s
        episodes.append(
            Episode(
                episode_id=f"{rec.recording_id}-e{i:03d}",
                episode_index=i,
                recording_id=rec.recording_id,
                start_s=start_s,
                end_s=end_s,
                start_frame=f0,
                stop_frame=f1,
                audio_start_sample=int(ws.sample_index(rec.recording_id, start_s)),
                audio_stop_sample=int(ws.sample_index(rec.recording_id, end_s)),
                source="file",
            )
        )
    write_episodes(ws.location, episodes)
    return root / "ws"


@pytest.fixture()
def ws(base_ws: Path, tmp_path: Path) -> Path:
    shutil.copytree(base_ws, tmp_path / "ws")
    return tmp_path / "ws"


@pytest.fixture(scope="module")
def noise(fixtures_dir: Path) -> dict[str, Path]:
    return {
        "esc50": fixtures_dir / "noise" / "esc50-mini",
        "robot": fixtures_dir / "noise" / "contact",
    }


def _config(noise: dict[str, Path], cache: Path, **kw) -> AugmentConfig:
    base = dict(
        esc50=noise["esc50"],
        robot_noise=noise["robot"],
        copies=2,
        seed=5,
        window_s=0.5,
        cache_dir=cache,
    )
    return AugmentConfig(**(base | kw))


def test_variants_are_written_beside_the_originals_and_aligned_with_them(ws, noise, tmp_path):
    recordings_before = _tree_digest(ws / "recordings")
    summary = augment_workspace(ws, _config(noise, tmp_path / "cache"), workers=1)
    assert summary.episodes == 3 and summary.copies == 2 and not summary.failed
    assert _tree_digest(ws / "recordings") == recordings_before  # originals untouched
    doc = read_run(ws)  # validates against schemas/augmentation.schema.json
    assert doc["banks"]["background"]["n_clips"] == 10 and doc["banks"]["robot"]["n_clips"] == 6
    episodes = Workspace.open(ws).episodes()
    variants = read_augmented(ws)
    assert [(v.episode_id, v.copy_index) for v in variants] == [
        (e.episode_id, k) for e in episodes for k in range(2)
    ]
    prov = read_provenance(ws / "augment" / "provenance.parquet")
    window = 24_000  # 0.5 s at 48 kHz
    w = Workspace.open(ws)
    for v, e in zip(variants, [e for e in episodes for _ in range(2)], strict=True):
        audio = v.load()
        original = w.read_audio(e.recording_id, e.audio_start_sample, e.audio_stop_sample)
        assert audio.shape == original.shape and audio.dtype == np.float32
        np.testing.assert_array_equal(audio[:, 1], original[:, 1])  # environment mic untouched
        rows = prov[(prov.episode_id == e.episode_id) & (prov.copy_index == v.copy_index)]
        assert list(rows.window_start_sample) == list(range(0, v.n_samples, window))
        for row in rows.itertuples():
            a, b = row.window_start_sample, row.window_start_sample + row.n_samples
            got, clean = audio[a:b, 0], original[a:b, 0]
            if not (row.background_applied or row.robot_applied):
                assert got.tobytes() == clean.tobytes()  # nothing fired: the clean window
            else:
                noise_db = 20 * np.log10(rms(got.astype(np.float64) - clean) / row.reference_rms)
                n_sources = int(row.background_applied) + int(row.robot_applied)
                # same-scale: each source at the window's level, sources add in power
                assert abs(noise_db - 10 * np.log10(n_sources)) < 1.5
    fired = prov.background_applied.sum(), prov.robot_applied.sum()
    assert (summary.background_applied, summary.robot_applied) == fired
    assert 0 < fired[0] < len(prov) and 0 < fired[1] < len(prov)


def test_output_is_byte_identical_with_one_and_two_workers(base_ws, noise, tmp_path):
    outs = []
    for workers in (1, 2):
        ws = tmp_path / f"ws{workers}"
        shutil.copytree(base_ws, ws)
        augment_workspace(ws, _config(noise, tmp_path / f"cache{workers}"), workers=workers)
        outs.append(ws / "augment")
    one, two = outs
    assert (one / "provenance.parquet").read_bytes() == (two / "provenance.parquet").read_bytes()
    stores = sorted(p.name for p in (one / "episodes").iterdir())
    assert len(stores) == 3 and stores == sorted(p.name for p in (two / "episodes").iterdir())
    for name in stores:
        a = zarr.open_array(str(one / "episodes" / name / "audio"), mode="r")[:]
        b = zarr.open_array(str(two / "episodes" / name / "audio"), mode="r")[:]
        assert a.dtype == np.float32 and a.tobytes() == b.tobytes()
    # and a different seed gives different audio
    ws3 = tmp_path / "ws3"
    shutil.copytree(base_ws, ws3)
    augment_workspace(ws3, replace(_config(noise, tmp_path / "cache1"), seed=6), workers=1)
    a = zarr.open_array(str(one / "episodes" / stores[1] / "audio"), mode="r")[:]
    c = zarr.open_array(str(ws3 / "augment" / "episodes" / stores[1] / "audio"), mode="r")[:]
    assert a.tobytes() != c.tobytes()


def test_provenance_rebuilds_every_variant_exactly(ws, noise, tmp_path):
    config = _config(
        noise, tmp_path / "cache", mix=MixConfig(level="snr", snr_db_min=-5, snr_db_max=15)
    )
    augment_workspace(ws, config, workers=1)
    for v in read_augmented(ws):
        # a fresh cache: the noise is decoded from the files again
        rebuilt = rebuild_variant(ws, v.episode_id, v.copy_index, cache_dir=tmp_path / "fresh")
        assert rebuilt.tobytes() == v.load_mixed().tobytes()
    prov = pq.read_table(ws / "augment" / "provenance.parquet").to_pandas()
    fired = prov[prov.background_applied]
    assert fired.background_snr_db.between(-5, 15).all() and fired.background_clip_id.notna().all()
    with pytest.raises(WorkspaceError, match="no augmented copy 5"):
        rebuild_variant(ws, read_augmented(ws)[0].episode_id, 5)


def test_baselines_apply_to_whole_episodes_and_rebuild_exactly(ws, noise, tmp_path):
    config = _config(
        noise,
        tmp_path / "cache",
        robot_noise=None,
        copies=1,
        mix=MixConfig(p_background=0.0),
        baselines=BaselineConfig(mask_below_hz=500.0),
    )
    summary = augment_workspace(ws, config, workers=1)
    assert summary.background_applied == 0 and summary.robot_applied == 0
    w = Workspace.open(ws)
    for v in read_augmented(ws):
        clean = w.read_audio(v.recording_id, v.audio_start_sample, v.audio_stop_sample)[:, 0]
        # noise masking alone (the paper's ablation): exactly the mask of the clean episode
        assert v.load_mixed()[:, 0].tobytes() == mask_below_hz(clean, v.sample_rate_hz).tobytes()
        assert rebuild_variant(ws, v.episode_id, 0).tobytes() == v.load_mixed().tobytes()
    assert read_run(ws)["config"]["baselines"]["mask_below_hz"] == 500.0


def test_level_reference_can_be_the_episode_or_the_whole_dataset(ws, noise, tmp_path):
    w = Workspace.open(ws)
    episodes = Workspace.open(ws).episodes()
    contact = {
        e.episode_id: w.read_audio(e.recording_id, e.audio_start_sample, e.audio_stop_sample)[:, 0]
        for e in episodes
    }
    augment_workspace(ws, _config(noise, tmp_path / "c", level_reference="episode"), workers=1)
    prov = read_provenance(ws / "augment" / "provenance.parquet")
    for episode_id, g in prov.groupby("episode_id"):
        assert np.allclose(g.reference_rms, rms(contact[episode_id]), rtol=1e-12)
    cfg = _config(noise, tmp_path / "c", level_reference="dataset", force=True)
    augment_workspace(ws, cfg, workers=1)
    prov = read_provenance(ws / "augment" / "provenance.parquet")
    everything = np.concatenate(list(contact.values()))
    assert np.allclose(prov.reference_rms, rms(everything), rtol=1e-9)
    assert read_run(ws)["config"]["dataset_reference_rms"] == pytest.approx(rms(everything))


def test_existing_output_needs_force_and_a_failed_episode_does_not_stop_the_rest(
    ws, noise, tmp_path
):
    cache = tmp_path / "cache"
    augment_workspace(ws, _config(noise, cache, copies=1), workers=1)
    before = _tree_digest(ws / "augment")
    with pytest.raises(WorkspaceError, match="--force"):
        augment_workspace(ws, _config(noise, cache, copies=3), workers=1)
    assert _tree_digest(ws / "augment") == before  # nothing lost
    episodes = Workspace.open(ws).episodes()
    empty = replace(episodes[1], audio_stop_sample=episodes[1].audio_start_sample)
    write_episodes(Workspace.open(ws).location, [episodes[0], empty, episodes[2]])
    summary = augment_workspace(ws, _config(noise, cache, copies=3, force=True), workers=1)
    assert summary.episodes == 2 and [f[0] for f in summary.failed] == [empty.episode_id]
    assert "no audio samples" in summary.failed[0][1]
    assert {v.episode_id for v in read_augmented(ws)} == {
        episodes[0].episode_id,
        episodes[2].episode_id,
    }
    assert read_run(ws)["failed"][0]["episode_id"] == empty.episode_id
    with pytest.raises(ConfigError, match="nothing to do"):
        AugmentConfig()
    with pytest.raises(ConfigError, match="mix channel 2"):
        augment_workspace(ws, _config(noise, cache, mix_channels=(0, 2), force=True), workers=1)


def test_the_cli_augments_with_filters_and_reports_bad_noise_folders(ws, noise, tmp_path, capsys):
    code = main(
        [
            "augment", str(ws),
            "--esc50", str(noise["esc50"]),
            "--esc50-folds", "1,2,3",
            "--robot-noise", str(noise["robot"]),
            "--copies", "2", "--seed", "3", "--window-s", "1.0",
            "--level", "snr", "--snr-db-min", "0", "--snr-db-max", "10",
            "--cache-dir", str(tmp_path / "cache"), "-j", "1",
        ]
    )  # fmt: skip
    assert code == 0, capsys.readouterr().err
    assert "3 episodes x 2 copies" in capsys.readouterr().out  # the result, on stdout
    assert len(read_augmented(ws)) == 6
    prov = read_provenance(ws / "augment" / "provenance.parquet")
    used = set(prov.background_clip_id.dropna())
    assert used and all(c.split("/")[1][0] in "123" for c in used)  # fold 4 and 5 held out
    assert read_run(ws)["config"]["esc50_filter"]["folds"] == [1, 2, 3]

    no_meta = tmp_path / "esc-no-meta"
    shutil.copytree(noise["esc50"] / "audio", no_meta / "audio")
    code = main(["augment", str(ws), "--esc50", str(no_meta), "--force", "-q"])
    err = capsys.readouterr().err
    assert code == 2 and "ERROR:" in err and str(no_meta / "meta" / "esc50.csv") in err
    code = main(["augment", str(ws), "--robot-noise", str(tmp_path / "nowhere"), "--force", "-q"])
    err = capsys.readouterr().err
    assert code == 2 and "nowhere" in err and "does not exist" in err
    code = main(
        [
            "augment",
            str(ws),
            "--esc50",
            str(noise["esc50"]),
            "--esc50-categories",
            "rain",
            "--force",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and "rain" in err
    assert len(read_augmented(ws)) == 6  # failed runs left the earlier output in place
    assert Esc50FilterConfig(folds=(1, 2, 3)).as_dict()["folds"] == [1, 2, 3]


def test_a_variant_chunk_copied_from_another_episodes_store_is_refused(ws, noise, tmp_path):
    """Each episode's store is bound to its episode id (store/checked.py): a valid chunk
    copied from another episode's store is damage, not that episode's noise."""
    from maniwav_data.errors import StoredDataError

    augment_workspace(ws, _config(noise, tmp_path / "cache"), workers=1)
    first, second = sorted((ws / "augment" / "episodes").glob("*.zarr"))[:2]
    chunk = next(
        p for p in sorted((first / "audio").rglob("*")) if p.is_file() and p.name != "zarr.json"
    )
    target = second / chunk.relative_to(first)
    assert target.read_bytes() != chunk.read_bytes()
    target.write_bytes(chunk.read_bytes())
    victim = next(v for v in read_augmented(ws) if Path(v.store).name == second.name)
    with pytest.raises(StoredDataError, match="is not the chunk written there") as err:
        victim.load_mixed()
    assert "maniwav augment --force" in err.value.message
