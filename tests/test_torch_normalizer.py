"""Normalizer fields: range and identity maps, streaming statistics, the params layout."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from maniwav_data.torch.normalizer import (  # noqa: E402
    Normalizer,
    RunningStats,
    concat_fields,
    identity_field,
    nominal_stats,
    range_field,
)


def test_running_stats_equal_numpy_over_all_leading_axes() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 2.0, (50, 16, 4))
    acc = RunningStats(4)
    for chunk in np.array_split(x, 7):
        acc.add(chunk)
    acc.add(np.zeros((0, 16, 4)))
    flat = x.reshape(-1, 4)
    s = acc.stats()
    np.testing.assert_allclose(s["min"], flat.min(0))
    np.testing.assert_allclose(s["max"], flat.max(0))
    np.testing.assert_allclose(s["mean"], flat.mean(0))
    np.testing.assert_allclose(s["std"], flat.std(0), rtol=1e-9)
    with pytest.raises(ValueError):
        RunningStats(2).stats()


def test_range_field_maps_min_max_to_minus_one_one_and_centres_constants() -> None:
    stats = {
        "min": np.array([-2.0, 0.5, 1.0]),
        "max": np.array([2.0, 1.5, 1.0]),  # last dimension is constant
        "mean": np.zeros(3),
        "std": np.ones(3),
    }
    f = range_field(stats)
    lo = f.normalize(torch.tensor([-2.0, 0.5, 1.0]))
    hi = f.normalize(torch.tensor([2.0, 1.5, 1.0]))
    torch.testing.assert_close(lo, torch.tensor([-1.0, -1.0, 0.0]))
    torch.testing.assert_close(hi, torch.tensor([1.0, 1.0, 0.0]))
    x = torch.tensor([[0.3, 0.7, 1.0]])
    torch.testing.assert_close(f.unnormalize(f.normalize(x)), x)
    assert f.stats["min"].dtype == torch.float32


def test_identity_concat_and_params_layout() -> None:
    ident = identity_field(nominal_stats(0.0, 1.0, 2))
    torch.testing.assert_close(
        ident.normalize(torch.tensor([0.25, 0.75])), torch.tensor([0.25, 0.75])
    )
    assert float(ident.stats["std"][0]) == pytest.approx(1 / np.sqrt(12))
    rng_f = range_field(
        {"min": np.zeros(1), "max": np.full(1, 4.0), "mean": np.ones(1), "std": np.ones(1)}
    )
    both = concat_fields([rng_f, ident])
    torch.testing.assert_close(
        both.normalize(torch.tensor([4.0, 0.5, 0.5])), torch.tensor([1.0, 0.5, 0.5])
    )
    n = Normalizer({"action": both, "camera0_rgb": ident})
    assert n.keys() == ["action", "camera0_rgb"] and list(n) == n.keys()
    out = n.normalize({"action": torch.tensor([0.0, 0.0, 0.0]), "other": torch.tensor([9.0])})
    torch.testing.assert_close(out["action"], torch.tensor([-1.0, 0.0, 0.0]))
    torch.testing.assert_close(out["other"], torch.tensor([9.0]))
    torch.testing.assert_close(n.unnormalize(out)["action"], torch.zeros(3))
    params = n.params_dict()
    assert set(params["action"]) == {"scale", "offset", "input_stats"}
    assert set(params["action"]["input_stats"]) == {"min", "max", "mean", "std"}
