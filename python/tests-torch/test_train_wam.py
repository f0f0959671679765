"""Tests of python/train_wam.py's training-time action conditioning (--prefix-conditioning) and the
flags that go with it; no dataset needed.

These tests need torch, which the test command's ``.venv`` (python/requirements-test.txt) leaves
out, so the test command runs them in ``.venv-lerobot``, its one venv with a torch (LeRobot's 2.10;
the training set pins 2.13, whose CUDA wheels the test command does not install). The code under
test uses nothing that differs between the two. Run from the repository root:
``.venv-lerobot/bin/python -m pytest python/tests-torch -q``, or with ``.venv/bin/python`` after
``scripts/setup-python.sh train``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

PYTHON_DIR = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(PYTHON_DIR))
import train_wam  # noqa: E402
import wam_models  # noqa: E402


class Oracle:
    """Duck-types the FastWAM-style model for fastwam_loss: its velocity is the flow target
    `a - noise` on the actions that are not committed and `junk` on those that are, and it keeps
    what the decoder was given."""

    def __init__(self, max_d: int, noise: torch.Tensor, junk: float = 100.0):
        self.arch = SimpleNamespace(prefix_conditioning=max_d)
        self.noise, self.junk, self.seen = noise, junk, {}

    def enc(self, state, task, image=None):
        return state

    def context(self, features, task):
        return features

    def future_states(self, features):
        return self.future

    def velocity(self, x, times, ctx):
        self.seen = {"x": x, "times": times}
        v = self.a - self.noise
        held = times[..., 0] == 1.0 if times.dim() == 3 else torch.zeros(v.shape[:2], dtype=torch.bool)
        return torch.where(held[..., None], torch.full_like(v, self.junk), v)


def batch(b: int = 4, h: int = 6, a: int = 2) -> dict:
    g = torch.Generator().manual_seed(1)
    return {"state": torch.randn(b, 3, generator=g), "task": torch.zeros(b, 2),
            "actions": torch.randn(b, h, a, generator=g), "future": torch.randn(b, 1, 3, generator=g)}


def draws(b: dict, max_d: int, seed: int):
    """fastwam_loss's random draws, in its order: noise, the flow time, the committed counts."""
    g = torch.Generator().manual_seed(seed)
    a = b["actions"]
    noise = torch.randn(a.shape, generator=g)
    tau = torch.rand(a.shape[0], 1, generator=g)
    d = torch.randint(0, max_d + 1, (a.shape[0], 1), generator=g)
    return noise, tau, d


def loss(model: Oracle, b: dict, seed: int) -> float:
    model.a, model.future = b["actions"], b["future"]
    return float(train_wam.fastwam_loss(model, b, torch.Generator().manual_seed(seed)))


def test_committed_actions_are_held_clean_at_time_one_and_left_out_of_the_loss():
    b = batch()
    noise, tau, d = draws(b, 3, seed=7)
    m = Oracle(3, noise)
    # The velocity is exact where the loss looks and junk where the actions are committed: 0.
    assert loss(m, b, seed=7) == 0.0
    assert d.min() < d.max(), "the seed draws different prefix lengths"
    a = b["actions"]
    for i in range(a.shape[0]):
        k = int(d[i])
        assert torch.equal(m.seen["x"][i, :k], a[i, :k]), "committed actions are clean data"
        want = (1 - tau[i]) * noise[i, k:] + tau[i] * a[i, k:]
        assert torch.allclose(m.seen["x"][i, k:], want), "the rest is on the flow's straight path"
        assert torch.equal(m.seen["times"][i, :k, 0], torch.ones(k))
        assert torch.equal(m.seen["times"][i, k:, 0], tau[i].expand(a.shape[1] - k))
    # A velocity off by 1 on every free value costs exactly 1 (the mean over the free actions).
    m.noise = noise - 1.0
    assert loss(m, b, seed=7) == pytest.approx(1.0)


def test_without_prefix_conditioning_the_loss_is_the_plain_flow_loss():
    b = batch()
    g = torch.Generator().manual_seed(3)
    noise = torch.randn(b["actions"].shape, generator=g)
    m = Oracle(0, noise - 0.5)
    # Off by 0.5 everywhere, every action in the loss: 0.25; one flow time for the whole chunk.
    assert loss(m, b, seed=3) == pytest.approx(0.25)
    assert m.seen["times"].shape == (4, 1)


def test_per_action_flow_times_equal_to_one_time_give_the_same_velocity():
    torch.manual_seed(0)
    model = wam_models.build("fastwam", 2, {"d": 8, "heads": 2, "layers": 1, "ctx": 2, "enc_hidden": 8,
                                            "mlp_hidden": 8}, horizon=5)
    x, ctx = torch.randn(3, 5, 5), torch.randn(3, 2, 8)
    tau = torch.rand(3, 1)
    one = model.velocity(x, tau, ctx)
    each = model.velocity(x, tau[:, None, :].expand(3, 5, 1), ctx)
    assert torch.allclose(one, each, atol=1e-6)


def test_the_card_names_prefix_conditioning_only_when_it_is_on():
    assert "prefix_conditioning" not in wam_models.FastWamArch().to_dict()
    assert wam_models.FastWamArch(prefix_conditioning=8).to_dict()["prefix_conditioning"] == 8


@pytest.mark.parametrize("argv, says", [
    (["--prefix-conditioning", "-1"], "a count >= 0"),
    (["--prefix-conditioning", "4", "--family", "motus"], "for the fastwam family only"),
    (["--freeze-encoder"], "give --init a model folder"),
])
def test_bad_flags_are_refused_before_any_data_is_read(argv, says, capsys, tmp_path):
    base = ["--family", "fastwam", "--dataset", str(tmp_path), "--out", str(tmp_path / "out")]
    with pytest.raises(SystemExit):
        train_wam.main(base + argv)
    assert says in capsys.readouterr().err


def test_the_weight_average_leaves_frozen_weights_bit_for_bit():
    model = torch.nn.Sequential(torch.nn.Linear(3, 3), torch.nn.Linear(3, 1))
    model[0].requires_grad_(False)
    averaged = {k: v.detach().clone() for k, v in model.state_dict().items()}
    with torch.no_grad():
        model[1].weight.add_(1.0)
    before = averaged["0.weight"].clone()
    train_wam.ema_update(averaged, model, 0.9)
    assert torch.equal(averaged["0.weight"], before)
    # 0.9 w + 0.1 (w + 1) = w + 0.1 for the weight that trains.
    assert torch.allclose(averaged["1.weight"], model[1].weight - 0.9)
