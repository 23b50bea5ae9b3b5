"""The ManiWAV drop-in dataset without ManiWAV's code (its train.py runs it in
tests/test_torch_adapter.py): arguments as ``umi_maniwav.yaml`` passes them, samples equal
to ManiwavDataset's with ManiWAV's window end, spec_stats.pkl, and refusals."""

from __future__ import annotations

import copy
import pickle
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from test_torch_adapter import POSE_REPR, SHAPE_META  # noqa: E402

from maniwav_data.errors import ConfigError  # noqa: E402
from maniwav_data.media.features import AstConfig  # noqa: E402
from maniwav_data.torch import DatasetConfig, ManiwavDataset, Normalizer, SamplerConfig  # noqa: E402
from maniwav_data.torch.demo import TrainingExportSpec, write_training_export  # noqa: E402
from maniwav_data.torch.maniwav_dropin import UmiManiwavDataset, read_spec_stats  # noqa: E402

AST_META = copy.deepcopy(SHAPE_META)
AST_META["obs"]["mic_0"].update(shape=[64], horizon=200)
MANIWAV_END = SamplerConfig(audio_end_after_frame_s=1 / 60)


@pytest.fixture(scope="module")
def export(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("dropin")
    return write_training_export(root, TrainingExportSpec(n_demos=3, duration_s=3.5))


def test_raw_blocks_are_the_window_ending_where_maniwavs_ends(export: Path) -> None:
    drop = UmiManiwavDataset(SHAPE_META, str(export), pose_repr=POSE_REPR, seed=42, val_ratio=0.3)
    ours = ManiwavDataset(
        export, DatasetConfig(audio_features="raw", sampler=MANIWAV_END, val_ratio=0.3, seed=42)
    )
    assert len(drop) == len(ours)
    for i in (0, 17, len(ours) - 1):
        a, b = drop[i], ours[i]
        assert a["obs"]["mic_0"].shape == (120, 800)
        np.testing.assert_array_equal(
            a["obs"]["mic_0"].numpy().reshape(-1), b["obs"]["mic_0"].numpy()
        )
        for key in (
            "camera0_rgb",
            "robot0_eef_pos",
            "robot0_eef_rot_axis_angle",
            "robot0_gripper_width",
        ):
            np.testing.assert_array_equal(a["obs"][key].numpy(), b["obs"][key].numpy())
        np.testing.assert_array_equal(a["action"].numpy(), b["action"].numpy())
    # the window ends 800 samples after the frame's audio sample
    info = drop.describe(17)
    start = int(drop.audio_start_index[info.current_frame])
    assert info.audio_window == (start + 800 - 96_000, start + 800)
    val, val_ours = drop.get_validation_dataset(), ours.get_validation_dataset()
    assert isinstance(val, UmiManiwavDataset) and len(val) == len(val_ours) > 0
    batch = next(iter(torch.utils.data.DataLoader(drop, batch_size=3)))
    assert batch["obs"]["mic_0"].shape == (3, 120, 800)


def test_ast_features_and_spec_stats(export: Path, tmp_path: Path) -> None:
    drop = UmiManiwavDataset(AST_META, str(export), pose_repr=POSE_REPR, audio_features="ast")
    ours = ManiwavDataset(export, DatasetConfig(audio_features="ast", sampler=MANIWAV_END))
    sample = drop[5]["obs"]["mic_0"]
    assert sample.shape == (200, 64)
    np.testing.assert_array_equal(sample.numpy(), ours[5]["obs"]["mic_0"].numpy())
    # get_normalizer(output_dir=...) writes ManiWAV's spec_stats.pkl and (without
    # diffusion_policy importable) returns our Normalizer with the same statistics
    normalizer = drop.get_normalizer(output_dir=str(tmp_path))
    assert isinstance(normalizer, Normalizer)
    with (tmp_path / "spec_stats.pkl").open("rb") as f:
        written = pickle.load(f)
    assert written == normalizer.spec_stats == ours.get_normalizer().spec_stats
    assert set(written["mic_0"]) == {"min", "max", "mean", "std"}
    # a later dataset given that folder scales with those statistics, as ManiWAV's encoder
    # does with norm_spec.stats_dir
    scaled = UmiManiwavDataset(
        AST_META,
        str(export),
        pose_repr=POSE_REPR,
        audio_features="ast",
        ast_stats_dir=str(tmp_path),
    )
    s = written["mic_0"]
    expect = ManiwavDataset(
        export,
        DatasetConfig(
            audio_features="ast",
            sampler=MANIWAV_END,
            ast=AstConfig(spec_min=s["min"], spec_max=s["max"]),
        ),
    )
    assert scaled.ast_stats_source.endswith("spec_stats.pkl")
    np.testing.assert_array_equal(
        scaled[5]["obs"]["mic_0"].numpy(), expect[5]["obs"]["mic_0"].numpy()
    )
    assert not np.array_equal(scaled[5]["obs"]["mic_0"].numpy(), sample.numpy())
    # numpy scalars, as ManiWAV's spec_to_stats writes them, are read too
    (tmp_path / "np").mkdir()
    with (tmp_path / "np" / "spec_stats.pkl").open("wb") as f:
        pickle.dump({"mic_0": {k: np.float32(v) for k, v in s.items()}}, f)
    assert read_spec_stats(tmp_path / "np")["mic_0"]["max"] == pytest.approx(s["max"], rel=1e-6)
    assert read_spec_stats(tmp_path / "none") is None


class _Hostile:
    def __reduce__(self):
        return (print, ("ran",))


def test_a_spec_stats_pickle_that_would_run_code_is_refused(tmp_path: Path) -> None:
    with (tmp_path / "spec_stats.pkl").open("wb") as f:
        pickle.dump({"mic_0": {"min": _Hostile()}}, f)
    with pytest.raises(ConfigError, match=r"refused builtins\.print"):
        read_spec_stats(tmp_path)


def test_augmentation_modules_apply_to_training_samples_only(export: Path) -> None:
    class AddOne(torch.nn.Module):  # stands in for ManiWAV's NoiseAug (flat in, flat out)
        key = None

        def forward(self, audio):
            return np.reshape(audio, -1) + 1.0

    meta = copy.deepcopy(SHAPE_META)
    meta["obs"]["mic_0"]["aug"] = [AddOne()]
    drop = UmiManiwavDataset(meta, str(export), pose_repr=POSE_REPR, val_ratio=0.3)
    clean = UmiManiwavDataset(SHAPE_META, str(export), pose_repr=POSE_REPR, val_ratio=0.3)
    assert meta["obs"]["mic_0"]["aug"][0].key == "mic_0"  # as ManiWAV's __init__ sets it
    np.testing.assert_array_equal(drop[3]["obs"]["mic_0"], clean[3]["obs"]["mic_0"] + 1.0)
    val, clean_val = drop.get_validation_dataset(), clean.get_validation_dataset()
    np.testing.assert_array_equal(val[0]["obs"]["mic_0"], clean_val[0]["obs"]["mic_0"])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda m: m["obs"]["robot0_eef_pos"].update(latency_steps=2.5), "latency_steps 2.5"),
        (lambda m: m["obs"]["camera0_rgb"].update(shape=[3, 96, 96]), "does not match the export"),
        (lambda m: m["obs"]["robot0_gripper_width"].update(horizon=3), "horizon/down_sample_steps"),
        (lambda m: m["obs"].update(mic_7=dict(m["obs"]["mic_0"])), "names no channel"),
        (
            lambda m: m["obs"].update(robot0_eef_pos_abs={"shape": [1], "horizon": 2}),
            "low_dim keys",
        ),
        (lambda m: m["obs"]["mic_0"].update(shape=[800, 2]), "1-D shape"),
    ],
)
def test_shape_meta_it_cannot_honour_is_refused(export: Path, change, message: str) -> None:
    meta = copy.deepcopy(SHAPE_META)
    change(meta)
    with pytest.raises(ConfigError, match=message):
        UmiManiwavDataset(meta, str(export), pose_repr=POSE_REPR)


def test_other_refusals(export: Path) -> None:
    with pytest.raises(ConfigError, match="legacy"):
        UmiManiwavDataset(SHAPE_META, str(export))  # ManiWAV's default 'rel'
    with pytest.raises(ConfigError, match="needs shape_meta shape \\[64\\], horizon 200"):
        UmiManiwavDataset(SHAPE_META, str(export), pose_repr=POSE_REPR, audio_features="ast")
    with pytest.raises(ConfigError, match="repeat_frame_prob"):
        UmiManiwavDataset(SHAPE_META, str(export), pose_repr=POSE_REPR, repeat_frame_prob=0.1)
    with pytest.raises(ConfigError, match="temporally_independent"):
        UmiManiwavDataset(
            SHAPE_META, str(export), pose_repr=POSE_REPR, temporally_independent_normalization=True
        )
