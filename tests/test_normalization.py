"""Tests of torchrl_has.modules.normalization: RunningNorm and ObservationNorm."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_has.modules import ObservationNorm, RunningNorm


def data(n=300, dim=3, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(loc=[10.0, -3.0, 0.5], scale=[3.0, 0.5, 0.1], size=(n, dim)).astype(np.float32)


@pytest.mark.parametrize(
    "splits",
    [
        [300],
        [100, 100, 100],
        [1, 299],
        [7, 0, 150, 1, 142],
        [1] * 20 + [280],
        [299, 1],
    ],
)
def test_merged_statistics_match_numpy(splits):
    x = data()
    norm = RunningNorm(3)
    start = 0
    for n in splits:
        norm.update(torch.from_numpy(x[start : start + n]))
        start += n
    assert start == len(x)
    x64 = x.astype(np.float64)
    np.testing.assert_allclose(norm.mean.numpy(), x64.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(norm.var.numpy(), x64.var(0), rtol=1e-4, atol=1e-7)
    assert norm.count.item() == len(x)


def test_update_accepts_leading_dims():
    x = torch.from_numpy(data(24))
    a, b = RunningNorm(3), RunningNorm(3)
    a.update(x.reshape(2, 3, 4, 3))
    b.update(x)
    torch.testing.assert_close(a.mean, b.mean)
    torch.testing.assert_close(a.var, b.var)
    assert a.count.item() == 24


def test_small_hand_example():
    norm = RunningNorm(1)
    norm.update(torch.tensor([[1.0], [3.0]]))
    norm.update(torch.tensor([[5.0], [7.0], [9.0]]))
    # 1, 3, 5, 7, 9: mean 5, population variance 8
    assert norm.mean.item() == pytest.approx(5.0)
    assert norm.var.item() == pytest.approx(8.0)
    assert norm(torch.tensor([[5.0 + 8**0.5]])).item() == pytest.approx(1.0)


def test_forward_standardises_and_clips():
    x = torch.from_numpy(data())
    norm = RunningNorm(3, clip=2.0)
    norm.update(x)
    mean, std = x.double().mean(0), x.double().std(0, unbiased=False)
    z = norm(x)
    expected = ((x.double() - mean) / std).clamp(-2, 2).float()
    torch.testing.assert_close(z, expected, rtol=1e-4, atol=1e-4)
    assert z.max().item() == pytest.approx(2.0) and z.min().item() == pytest.approx(-2.0)
    far = torch.tensor([[1e6, -1e6, 0.5]])
    out = norm(far)
    assert out[0, 0].item() == 2.0 and out[0, 1].item() == -2.0
    # default clip 5
    d = RunningNorm(3)
    d.update(x)
    out = d(far)
    assert out[0, 0].item() == 5.0 and out[0, 1].item() == -5.0


def test_before_any_update_is_identity_within_clip():
    norm = RunningNorm(2)
    x = torch.tensor([[0.3, -4.0], [7.0, -9.0]])
    torch.testing.assert_close(norm(x), torch.tensor([[0.3, -4.0], [5.0, -5.0]]))


def test_std_is_floored_at_eps():
    norm = RunningNorm(2, clip=1000.0, eps=0.01)
    norm.update(torch.full((10, 2), 3.0))  # zero variance
    assert torch.all(norm.var == 0)
    torch.testing.assert_close(norm(torch.tensor([[3.5, 2.0]])), torch.tensor([[50.0, -100.0]]))


def test_norm_statistics_are_buffers_in_state_dict():
    norm = RunningNorm(3)
    norm.update(torch.from_numpy(data(50)))
    sd = norm.state_dict()
    assert set(sd) == {"mean", "var", "count"}
    other = RunningNorm(3)
    other.load_state_dict(sd)
    x = torch.randn(4, 3)
    torch.testing.assert_close(other(x), norm(x))
    assert len(list(norm.parameters())) == 0


@pytest.mark.parametrize("dim", [0, -1])
def test_bad_dim_raises(dim):
    with pytest.raises(ValueError, match="dim"):
        RunningNorm(dim)
    with pytest.raises(ValueError, match="dim"):
        ObservationNorm(dim)


def test_bad_clip_raises():
    with pytest.raises(ValueError, match="clip"):
        RunningNorm(2, clip=0.0)


def test_observation_norm_writes_root_and_next_and_keeps_raw():
    x = torch.from_numpy(data(40))
    nxt = x + 1.0
    td = TensorDict({"observation": x.clone(), "next": {"observation": nxt.clone()}}, [40])
    norm = ObservationNorm(3)
    norm.update(td)
    mean, std = x.double().mean(0), x.double().std(0, unbiased=False)
    out = norm(td)
    assert out is td
    torch.testing.assert_close(out["observation"], x)  # raw unchanged
    torch.testing.assert_close(out["next", "observation"], nxt)
    torch.testing.assert_close(
        out["observation_norm"], ((x.double() - mean) / std).clamp(-5, 5).float(), rtol=1e-4, atol=1e-4
    )
    torch.testing.assert_close(
        out["next", "observation_norm"], ((nxt.double() - mean) / std).clamp(-5, 5).float(), rtol=1e-4, atol=1e-4
    )
    assert norm.in_keys == ["observation"] and norm.out_keys == ["observation_norm"]


def test_observation_norm_without_next_and_custom_keys():
    norm = ObservationNorm(2, in_key="obs", out_key="obs_n", clip=1.0)
    td = TensorDict({"obs": torch.tensor([[0.5, 3.0]])}, [1])
    out = norm(td)
    torch.testing.assert_close(out["obs_n"], torch.tensor([[0.5, 1.0]]))
    assert "next" not in out.keys()
    # "next" without the raw key: nothing written there
    td = TensorDict({"obs": torch.zeros(1, 2), "next": {"reward": torch.zeros(1, 1)}}, [1])
    out = norm(td)
    assert ("next", "obs_n") not in out.keys(True)


def test_observation_norm_update_reads_root_key_only():
    norm = ObservationNorm(1)
    td = TensorDict(
        {"observation": torch.tensor([[1.0], [3.0]]), "next": {"observation": torch.tensor([[100.0], [300.0]])}},
        [2],
    )
    norm.update(td)
    assert norm.norm.mean.item() == pytest.approx(2.0)
    assert norm.norm.var.item() == pytest.approx(1.0)


def test_a_disabled_observation_norm_passes_the_raw_observation_through():
    # large values that the enabled norm would clip at 5: the disabled one keeps them
    x = torch.from_numpy(data(40)) * 10.0
    td = TensorDict({"observation": x.clone(), "next": {"observation": x + 1.0}}, [40])
    norm = ObservationNorm(3, enabled=False)
    norm.update(td)
    assert norm.norm.count.item() == 0  # no statistics kept
    out = norm(td)
    torch.testing.assert_close(out["observation_norm"], x)
    torch.testing.assert_close(out["next", "observation_norm"], x + 1.0)
    assert (x.abs() > 5).any()
