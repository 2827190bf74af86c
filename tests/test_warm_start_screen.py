"""The warm-start screen (`research/warm_start_screen.py`): every variant begins
and trains a batch, and A2T's mixture is the mixture its docstring writes."""

import importlib.util
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from learning.config import TrainConfig
from sim.actions import N_ACTIONS

SCREEN = Path(__file__).resolve().parents[1] / "research" / "warm_start_screen.py"
VARIANTS = ("cold", "copy", "sp50", "critic", "model", "head", "advice", "a2t", "a2t90", "own")


@pytest.fixture(scope="module")
def screen():
    spec = importlib.util.spec_from_file_location("warm_start_screen", SCREEN)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _config(library) -> TrainConfig:
    """One batch of four episodes against `vertical`, the library's networks."""
    base = library.pairs["clockwise"].config
    return replace(base, opponent="vertical", seed=2, num_envs=4, total_timesteps=400)


@pytest.mark.parametrize("variant", VARIANTS)
def test_every_variant_begins_and_trains_a_batch(screen, untrained_library, variant):
    library, _ = untrained_library
    run = screen.trainer(variant, _config(library), library, "clockwise", own_level=-1e9)
    run.progress = False
    run.run(max_batches=1)
    assert run.batch == 1 and math.isfinite(run.history[0].mean_return)


def test_an_unknown_variant_is_one_clear_exit(screen, untrained_library):
    library, _ = untrained_library
    with pytest.raises(SystemExit, match="unknown variant 'nope'"):
        screen.trainer("nope", _config(library), library, "clockwise")


def test_a2t_is_the_attention_weighted_mixture_of_base_and_advice(screen, untrained_library):
    """w = softmax(bias) with the attention's last weights zeroed: w = (1, 2, 3, 4, 0) / 10 by
    hand, so pi = 0.1 base + 0.2 pi_1 + 0.3 pi_2 + 0.4 pi_3 + 0 pi_4."""
    library, _ = untrained_library
    run = screen.trainer("a2t", _config(library), library, "clockwise")
    mixture, latent = run.policy, library.pairs["clockwise"].config.model.latent_dim
    with torch.no_grad():
        mixture.attention[-1].weight.zero_()
        mixture.attention[-1].bias.copy_(torch.log(torch.tensor([1.0, 2, 3, 4, 1e-30])))
    g = torch.Generator().manual_seed(4)
    obs = torch.rand(6, 14, generator=g) * 4 - 2
    advice = F.softmax(torch.randn(6, 4, N_ACTIONS, generator=g), -1)
    z = torch.cat([torch.randn(6, latent, generator=g), advice.flatten(1)], -1)
    with torch.no_grad():
        log_p, values = mixture(obs, z)
        base_logits, base_values = mixture.inner(obs, z)
    expected = 0.1 * F.softmax(base_logits, -1) + (
        torch.tensor([0.2, 0.3, 0.4, 0.0])[:, None] * advice).sum(-2)
    np.testing.assert_allclose(log_p.exp(), expected, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(log_p.exp().sum(-1), np.ones(6), rtol=1e-6)
    assert torch.equal(values, base_values)


def test_a2t90_begins_at_nine_tenths_on_the_old_pair(screen, untrained_library):
    library, _ = untrained_library
    run = screen.trainer("a2t90", _config(library), library, "clockwise")
    bias = run.policy.attention[-1].bias.detach()
    w = F.softmax(bias, -1)
    old = 1 + list(library.pairs).index("clockwise")
    assert w[old].item() == pytest.approx(0.9, abs=1e-6)
    assert torch.equal(torch.cat([bias[:old], bias[old + 1:]]), torch.zeros(len(bias) - 1))


@pytest.mark.usefixtures("forget_plugins")
def test_the_screen_writes_its_curve_and_plot(screen, tmp_path, monkeypatch, capsys):
    """One batch of the screen's command on the shipped library, with `--curve`."""
    out = tmp_path / "cold.json"
    monkeypatch.setattr("sys.argv", ["warm_start_screen.py", "cold", "--batches", "1",
                                     "--curve", str(out)])
    screen.main()
    report = json.loads(out.read_text())
    (curve,) = [run["curve"] for run in report["runs"].values()]
    assert list(report["runs"]) == ["cold"] and [c["timesteps"] for c in curve] == [6400]
    assert out.with_suffix(".png").stat().st_size > 0
    assert f"wrote {out}" in capsys.readouterr().out
