"""Tests of the offline stage: losses, networks, training, agent and the library on disk."""

from __future__ import annotations

import json
import math
import os
import stat
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest
import torch

import bayeslab
from detection.references import reference_act
from learning import agent as agent_module
from learning.agent import Agent
from learning.config import TrainConfig
from learning.evaluate import episode_returns, evaluation_seeds, random_prey
from learning.library import FORMAT_VERSION, Library, TrainedPair, load_library, save_library
from learning.losses import a2c_loss, gae, mmd2, rbf_kernel, reconstruction_loss, vae_loss
from learning.models import (
    FEATURE_DIM,
    POLICY_FEATURE_DIM,
    ModelConfig,
    ObservationFeatures,
    OpponentModel,
    PolicyFeatures,
    build_models,
)
from learning.train import Trainer, derive_seed, train, train_library, world_seeds
from sim.actions import N_ACTIONS
from sim.config import DEFAULT_CONFIG
from sim.opponents import OPPONENT_NAMES
from sim.vector import VectorPredatorPrey

TINY_MODEL = ModelConfig(policy_hidden=16, embed_dim=16, encoder_hidden=16, latent_dim=4,
                         decoder_hidden=16)
TINY = TrainConfig(opponent="vertical", seed=3, num_envs=4, total_timesteps=4 * 100 * 2,
                   rollout_steps=50, mmd_samples=64, model=TINY_MODEL)
"""Two batches of four 100-step episodes with tiny networks: well under a second."""


def _states_equal(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _curve(trainer: Trainer) -> list[dict[str, float]]:
    """The learning curve without its wall-clock column."""
    return [{k: v for k, v in asdict(h).items() if k != "wall_s"} for h in trainer.history]


def _pair(seed: int = 0, opponent: str = "vertical") -> TrainedPair:
    config = replace(TINY, opponent=opponent, seed=seed)
    policy, model = build_models(config.model, seed=seed)
    return TrainedPair(opponent, policy.eval(), model.eval(), config, {"note": "untrained"})


def _rollout_actions(agent: Agent, seed: int = 11, n: int = 3, steps: int = 30) -> np.ndarray:
    envs = VectorPredatorPrey(n, opponent="clockwise")
    obs, _ = envs.reset(seed=seed)
    agent.reset(n, seed=5)
    out = []
    for _ in range(steps):
        actions = agent.act(obs)
        out.append(actions)
        obs, *_ = envs.step(actions)
    return np.stack(out)


# --------------------------------------------------------------------------- losses


def test_rbf_kernel_hand_case():
    x = torch.tensor([[0.0, 0.0]])
    y = torch.tensor([[3.0, 4.0]])
    k = rbf_kernel(x, y, (5.0, 1.0))
    assert k.item() == pytest.approx(math.exp(-25 / 50) + math.exp(-25 / 2))


def test_mmd2_unbiased_and_biased_hand_case():
    x = torch.tensor([[0.0], [1.0]])
    y = torch.tensor([[0.0], [2.0]])
    e = math.exp
    # Unbiased: xx = k(0,1) = e^-1/2, yy = k(0,2) = e^-2, xy = (1 + e^-2 + 2 e^-1/2) / 4.
    unbiased = e(-0.5) + e(-2) - (1 + e(-2) + 2 * e(-0.5)) / 2
    assert mmd2(x, y, (1.0,)).item() == pytest.approx(unbiased)
    assert unbiased < 0  # the U-statistic can be negative
    # Biased keeps the diagonal: (1 - e^-1/2) / 2.
    assert mmd2(x, y, (1.0,), unbiased=False).item() == pytest.approx((1 - e(-0.5)) / 2)
    assert mmd2(x, x, (1.0, 2.0), unbiased=False).item() == pytest.approx(0.0, abs=1e-7)


def test_mmd2_separates_distributions_and_has_finite_gradients():
    g = torch.Generator().manual_seed(0)
    a = torch.randn(200, 3, generator=g)
    b = torch.randn(200, 3, generator=g)
    shifted = (torch.randn(200, 3, generator=g) + 2.0).requires_grad_()
    same = mmd2(a, b, (1.0, 2.0))
    far = mmd2(shifted, b, (1.0, 2.0))
    assert abs(same.item()) < 0.02
    assert far.item() > 0.3
    far.backward()
    assert torch.isfinite(shifted.grad).all()
    with pytest.raises(ValueError):
        mmd2(a[:1], b, (1.0,))
    with pytest.raises(ValueError):
        mmd2(a, b[:, :2], (1.0,))


def test_gae_hand_case():
    rewards = torch.tensor([[1.0], [2.0]])
    values = torch.tensor([[0.5], [1.0]])
    next_value = torch.tensor([3.0])
    # lambda = 0.5: delta = [1.4, 3.7]; A_1 = 3.7, A_0 = 1.4 + 0.9 * 0.5 * 3.7.
    adv, target = gae(rewards, values, next_value, gamma=0.9, gae_lambda=0.5)
    assert adv[:, 0].tolist() == pytest.approx([3.065, 3.7])
    assert target[:, 0].tolist() == pytest.approx([3.565, 4.7])
    # lambda = 0: the one-step target r + gamma V(o') of equation (5).
    adv, target = gae(rewards, values, next_value, gamma=0.9, gae_lambda=0.0)
    assert target[:, 0].tolist() == pytest.approx([1 + 0.9 * 1.0, 2 + 0.9 * 3.0])
    assert adv[:, 0].tolist() == pytest.approx([1.4, 3.7])
    # lambda = 1: the n-step return bootstrapped from next_value.
    _, target = gae(rewards, values, next_value, gamma=0.9, gae_lambda=1.0)
    assert target[0, 0].item() == pytest.approx(1 + 0.9 * 2 + 0.81 * 3)


def test_a2c_loss_hand_case_equation_5():
    logits = torch.log(torch.tensor([[0.5, 0.25, 0.25]]))
    value = torch.tensor([1.0], requires_grad=True)
    # r = 1, gamma = 0.5, V(o', z') = 2: target 2, advantage 1.
    adv, target = gae(torch.tensor([[1.0]]), value.detach()[None], torch.tensor([2.0]),
                      gamma=0.5, gae_lambda=0.0)
    assert (adv.item(), target.item()) == (1.0, 2.0)
    loss = a2c_loss(logits, value, torch.tensor([0]), adv[0], target[0], ent_coef=0.1)
    ln2 = math.log(2)
    assert loss.value.item() == pytest.approx(0.5)
    assert loss.policy.item() == pytest.approx(ln2)
    assert loss.entropy.item() == pytest.approx(1.5 * ln2)
    assert loss.total.item() == pytest.approx(0.5 + ln2 - 0.1 * 1.5 * ln2)
    loss.total.backward()
    assert value.grad.item() == pytest.approx(-1.0)  # d/dV 0.5 (target - V)^2


def test_a2c_loss_gradient_only_through_log_prob_and_value():
    logits = torch.zeros(2, 5, requires_grad=True)
    values = torch.zeros(2)
    advantages = torch.tensor([1.0, 0.0], requires_grad=True)
    loss = a2c_loss(logits, values, torch.tensor([2, 4]), advantages, torch.zeros(2),
                    ent_coef=0.0)
    loss.total.backward()
    assert advantages.grad is None  # the advantage is a constant
    # d(-A log softmax)/dlogits at uniform logits: -(onehot - 1/5) * A / batch.
    expected = torch.full((5,), 0.1)
    expected[2] = -0.4
    assert torch.allclose(logits.grad[0], expected)
    assert torch.allclose(logits.grad[1], torch.zeros(5))


def test_reconstruction_and_vae_loss_hand_case():
    pred = torch.zeros(1, 3, 2)
    target = torch.ones(1, 3, 2)
    logits = torch.zeros(1, 3, 5)
    actions = torch.tensor([[0, 1, 4]])
    mse, ce = reconstruction_loss(pred, logits, target, actions)
    assert mse.item() == pytest.approx(1.0)
    assert ce.item() == pytest.approx(math.log(5))
    z = torch.tensor([[0.0], [1.0]])
    prior = torch.tensor([[0.0], [2.0]])
    loss = vae_loss(pred, logits, target, actions, z, prior, mmd_lambda=10.0, bandwidths=(1.0,),
                    obs_coef=2.0, action_coef=0.5)
    assert loss.total.item() == pytest.approx(2.0 + 0.5 * math.log(5)
                                              + 10.0 * mmd2(z, prior, (1.0,)).item())


# --------------------------------------------------------------------------- networks


def test_features_normalise_and_flag_unseen_predators():
    world = replace(DEFAULT_CONFIG, half_size=3.0, mask_value=-4.0)
    half = world.half_size
    obs = torch.tensor([[0.3, 0.6, 0.0, 1.2, 1.5, 0.6, -4.0, -4.0, 0.3, -2.4,
                         -1.5, 0.0, 2.4, 2.4]])
    f = ObservationFeatures(world)(obs)[0]
    assert f.shape == (FEATURE_DIM,)
    assert torch.allclose(f[:14], obs[0] / half)
    assert torch.allclose(f[14:20], torch.tensor([1.2, 0.0, 0.0, 0.0, 0.0, -3.0]) / half,
                          atol=1e-6)
    assert f[20:23].tolist() == [1.0, 0.0, 1.0]
    assert torch.allclose(f[23:27], torch.tensor([-1.8, -0.6, 2.1, 1.8]) / half, atol=1e-6)


def test_policy_features_say_how_close_bodies_are_nearest_predator_first():
    # Vision 2.5 m, so closeness c = 1 - d / 2.5. Prey at (2.5, -3); predator 0 at (2.5, -1)
    # (d 2, c 0.2, up), predator 1 unseen, predator 2 at (1.5, -3) (d 1, c 0.6, left); walls
    # +x 1.5 (c 0.4) and -y 1.0 (c 0.6) away, the others out of sight; obstacle 0 at (2.5, -0.5)
    # (d 2.5, c 0), obstacle 1 at (0.5, -3) (d 2, c 0.2, left).
    obs = torch.tensor([[2.5, -3.0, 0.0, 0.0, 2.5, -1.0, -5.0, -5.0, 1.5, -3.0,
                         2.5, -0.5, 0.5, -3.0]])
    f = PolicyFeatures(DEFAULT_CONFIG)(obs)[0]
    assert f.shape == (POLICY_FEATURE_DIM,)
    assert torch.equal(f[:FEATURE_DIM], ObservationFeatures(DEFAULT_CONFIG)(obs)[0])
    expected = [0.6, -1, 0, -0.6, 0,  # predator 2, the nearest
                0.2, 0, 1, 0, 0.2,  # predator 0
                0, 0, 0, 0, 0,  # predator 1, not seen
                0.4, 0, 0, 0.6,  # walls +x, +y, -x, -y
                0, 0.2, 0, 0, -0.2, 0]  # obstacles' closeness, then closeness * direction
    assert torch.allclose(f[FEATURE_DIM:], torch.tensor(expected), atol=1e-6)


def _awkward_observations(rng: np.random.Generator, n: int, world=DEFAULT_CONFIG) -> np.ndarray:
    """(n, 14) float32 observations with the cases the features treat apart: unseen predators,
    a predator on the prey (distance clamped), two at the same distance (a tie in the sort), a
    prey on a wall, an obstacle on the prey, signed zeros."""
    h = world.half_size
    obs = rng.uniform(-1.05 * h, 1.05 * h, (n, 14)).astype(np.float32)
    for k in range(3):
        obs[rng.random(n) < 0.4, 4 + 2 * k:6 + 2 * k] = world.mask_value
    near = rng.random(n) < 0.3
    obs[near, 4:6] = obs[near, 0:2] + rng.normal(0, 0.01, (near.sum(), 2)).astype(np.float32)
    on = rng.random(n) < 0.1
    obs[on, 6:8] = obs[on, 0:2]
    tie = rng.random(n) < 0.2  # predator 2 mirrored from predator 0 through the prey
    obs[tie, 8:10] = 2 * obs[tie, 0:2] - obs[tie, 4:6]
    obs[rng.random(n) < 0.1, 0] = h
    obs[rng.random(n) < 0.1, 10:12] = obs[0, 0:2]
    obs[rng.random((n, 14)) < 0.02] = -0.0
    return obs


@pytest.mark.parametrize("half_size", [DEFAULT_CONFIG.half_size, 3.0])
def test_numpy_features_are_the_modules_features_bit_for_bit(half_size):
    world = replace(DEFAULT_CONFIG, half_size=half_size, mask_value=-half_size - 1)
    rng = np.random.default_rng(4)
    base, policy = ObservationFeatures(world), PolicyFeatures(world)
    for n in (1, 2, 3, 5, 6, 17, 64, 300):
        for _ in range(20 if n < 100 else 2):
            obs = _awkward_observations(rng, n, world)
            with torch.no_grad():
                expected = policy(torch.from_numpy(obs)).numpy()
            assert base.numpy(obs).tobytes() == expected[:, :FEATURE_DIM].tobytes()
            assert policy.numpy(obs).tobytes() == expected.tobytes()
            assert policy.extend_numpy(base.numpy(obs)).tobytes() == expected.tobytes()


@pytest.mark.parametrize("half_size", [DEFAULT_CONFIG.half_size, 3.0])
def test_the_c_features_are_the_modules_features_bit_for_bit(half_size, monkeypatch):
    """And so are the agent's inputs without the C loops (an install without a compiler)."""
    pytest.importorskip("learning._feature_loops", reason="built by pip install with a compiler")
    world = replace(DEFAULT_CONFIG, half_size=half_size, mask_value=-half_size - 1)
    rng = np.random.default_rng(5)
    policy, model = build_models(TINY_MODEL, world, seed=0)
    for n in (1, 2, 3, 5, 6, 17, 64, 300):
        for _ in range(20 if n < 100 else 2):
            obs = _awkward_observations(rng, n, world)
            prev = rng.integers(-1, N_ACTIONS, n)
            with torch.no_grad():
                embed = model.embed_inputs(model.features(torch.from_numpy(obs)),
                                           torch.from_numpy(prev))
                expected = policy.features(torch.from_numpy(obs))
            inputs, features = agent_module._inputs_in_c(half_size, policy.features.reach, obs,
                                                         prev)
            assert inputs.shape == (1, n, FEATURE_DIM + N_ACTIONS)
            assert inputs[0].numpy().tobytes() == embed.numpy().tobytes()
            assert features.numpy().tobytes() == expected.numpy().tobytes()
            with monkeypatch.context() as patch:
                patch.setattr(agent_module, "_feature_loops", None)
                plain = agent_module._inputs(model, policy, obs, prev)
            assert plain[0].numpy().tobytes() == inputs.numpy().tobytes()
            assert plain[1].numpy().tobytes() == features.numpy().tobytes()
    with pytest.raises(ValueError, match="observations"):  # never a read past the rows
        agent_module._inputs_in_c(half_size, policy.features.reach, obs[:, :13], prev)


def test_build_models_is_seeded_and_leaves_global_rng_alone():
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    p1, m1 = build_models(TINY_MODEL, seed=7)
    assert torch.equal(before, torch.random.get_rng_state())
    p2, m2 = build_models(TINY_MODEL, seed=7)
    p3, _ = build_models(TINY_MODEL, seed=8)
    assert _states_equal(p1.state_dict(), p2.state_dict())
    assert _states_equal(m1.state_dict(), m2.state_dict())
    assert not _states_equal(p1.state_dict(), p3.state_dict())


def test_policy_logits_alone_are_forwards_logits_bit_for_bit():
    policy, _ = build_models(TINY_MODEL, seed=0)
    g = torch.Generator().manual_seed(1)
    obs, z = torch.randn(32, 14, generator=g), torch.randn(32, TINY_MODEL.latent_dim, generator=g)
    assert torch.equal(policy.logits(obs, z), policy(obs, z)[0])


def test_a2c_loss_never_reaches_the_vae_weights():
    policy, model = build_models(TINY_MODEL, seed=0)
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(6, 2, 14, generator=g)
    prev = torch.randint(-1, 5, (6, 2), generator=g)
    mean, logvar, _ = model.encode(obs, prev, model.initial_state(2))
    z = OpponentModel.sample(mean, logvar, g)  # a live graph back to the encoder
    logits, values = policy(obs, z)
    adv, target = gae(torch.randn(6, 2, generator=g), values, torch.zeros(2), gamma=0.99,
                      gae_lambda=0.95)
    loss = a2c_loss(logits, values, torch.randint(0, 5, (6, 2), generator=g), adv, target,
                    ent_coef=0.01)
    loss.total.backward()
    assert all(p.grad is None for p in model.parameters())
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in policy.parameters())
    # The VAE's own loss reaches the VAE, and not the policy.
    policy.zero_grad(set_to_none=True)
    pred_obs, pred_logits = model.decode(z)
    vl = vae_loss(pred_obs, pred_logits, torch.zeros(6, 2, 3, 14),
                  torch.zeros(6, 2, 3, dtype=torch.int64), z.reshape(-1, 4),
                  torch.randn(12, 4, generator=g), mmd_lambda=1.0, bandwidths=(1.0,))
    vl.total.backward()
    assert all(p.grad is not None for p in model.parameters())
    assert all(p.grad is None for p in policy.parameters())


def test_decoding_the_actions_alone_gives_the_bits_of_the_whole_decoder():
    _, model = build_models(ModelConfig(), seed=3)  # the library's sizes
    z = torch.randn(200, 40, ModelConfig().latent_dim, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        whole, alone = model.decode(z)[1], model.decode_actions(z)
    assert alone.shape == (200, 40, 3, 5)
    assert torch.equal(alone, whole)


def test_encoder_step_by_step_matches_sequence():
    _, model = build_models(TINY_MODEL, seed=1)
    g = torch.Generator().manual_seed(1)
    obs = torch.randn(5, 3, 14, generator=g)
    prev = torch.randint(-1, 5, (5, 3), generator=g)
    with torch.no_grad():
        mean, logvar, last = model.encode(obs, prev, model.initial_state(3))
        state = model.initial_state(3)
        for t in range(5):
            m, lv, state = model.encode_step(obs[t], prev[t], state)
            assert torch.allclose(m, mean[t], atol=1e-6)
            assert torch.allclose(lv, logvar[t], atol=1e-6)
    assert torch.allclose(state, last, atol=1e-6)


# --------------------------------------------------------------------------- training


def test_seeds_are_derived_and_distinct():
    assert derive_seed(0, 1, 2) == derive_seed(0, 1, 2)
    assert derive_seed(0, 1, 2) != derive_seed(0, 2, 1)
    a = world_seeds(0, "vertical", 0, 8)
    assert a == world_seeds(0, "vertical", 0, 8)
    assert len(set(a + world_seeds(0, "vertical", 1, 8) + world_seeds(0, "clockwise", 0, 8))) == 24
    assert evaluation_seeds(0, "vertical", 4) != a[:4]


def test_tiny_training_run_is_bit_identical_when_repeated():
    first = Trainer(TINY, progress=False).run()
    second = Trainer(TINY, progress=False).run()
    assert _curve(first) == _curve(second)
    assert _states_equal(first.policy.state_dict(), second.policy.state_dict())
    assert _states_equal(first.model.state_dict(), second.model.state_dict())
    assert first.updates == 4
    other = Trainer(replace(TINY, seed=4), progress=False).run()
    assert not _states_equal(first.policy.state_dict(), other.policy.state_dict())
    # Training must actually move both networks away from their initialisation.
    policy, model = build_models(TINY_MODEL, seed=derive_seed(TINY.seed, 0, 0))
    assert not _states_equal(policy.state_dict(), first.policy.state_dict())
    assert not _states_equal(model.state_dict(), first.model.state_dict())


def test_resumed_run_matches_uninterrupted_run(tmp_path):
    three = replace(TINY, total_timesteps=4 * 100 * 3)
    whole = Trainer(three, progress=False).run()
    checkpoint = tmp_path / "run.pt"
    Trainer(three, progress=False, checkpoint=checkpoint).run(max_batches=2)  # "interrupted"
    resumed = Trainer(three, progress=False, checkpoint=checkpoint)
    assert resumed.batch == 2
    resumed.run()
    assert _curve(resumed) == _curve(whole)
    assert _states_equal(whole.policy.state_dict(), resumed.policy.state_dict())
    assert _states_equal(whole.model.state_dict(), resumed.model.state_dict())
    with pytest.raises(ValueError, match="another training config"):
        Trainer(replace(three, policy_lr=1e-2), progress=False, checkpoint=checkpoint)
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="unreadable"):
        Trainer(three, progress=False, checkpoint=tmp_path / "bad.pt")


def test_observers_and_summary():
    class Count:
        steps = 0
        batches = 0

        def on_step(self, step):
            Count.steps += 1
            assert step.obs.shape == (4, 14) and step.predator_actions.shape == (4, 3)

        def on_batch(self, record):
            Count.batches += 1

    pair = train(TINY, observers=[Count()], progress=False)
    assert (Count.steps, Count.batches) == (200, 2)
    summary = pair.training
    assert summary["batches"] == 2 and summary["timesteps"] == 800
    assert len(summary["curve"]) == 2
    json.dumps(summary)
    with pytest.raises(ValueError, match="rollout_steps"):
        Trainer(replace(TINY, rollout_steps=30))
    with pytest.raises(ValueError, match="unknown opponent"):
        Trainer(replace(TINY, opponent="diagonal"))


def test_train_library_trains_one_pair_per_opponent():
    config = replace(TINY, total_timesteps=400)
    library = train_library(config, opponents=("vertical", "clockwise"), progress=False)
    assert library.names == ["vertical", "clockwise"]
    assert library["clockwise"].config.opponent == "clockwise"
    assert not _states_equal(library["vertical"].policy.state_dict(),
                             library["clockwise"].policy.state_dict())
    with pytest.raises(KeyError, match="horizontal"):
        library["horizontal"]
    # Two processes give the same pairs as one.
    parallel = train_library(config, opponents=("vertical", "clockwise"), workers=2,
                             progress=False)
    for name in library.names:
        assert _states_equal(parallel[name].state_dict(), library[name].state_dict())
        assert parallel[name].training["curve"] == library[name].training["curve"]


# --------------------------------------------------------------------------- agent


def test_agent_act_and_reconstruct_shapes_and_determinism():
    pair = _pair()
    greedy = _rollout_actions(pair.agent())
    assert greedy.shape == (30, 3) and greedy.dtype == np.int64
    assert ((greedy >= 0) & (greedy < 5)).all()
    assert np.array_equal(greedy, _rollout_actions(pair.agent()))
    sampled = _rollout_actions(pair.agent(greedy=False, seed=2))
    assert np.array_equal(sampled, _rollout_actions(pair.agent(greedy=False, seed=9)))  # reseed
    agent = pair.agent()
    with pytest.raises(RuntimeError):
        agent.act(np.zeros((2, 14), dtype=np.float32))
    agent.reset(2)
    with pytest.raises(ValueError):
        agent.act(np.zeros((3, 14), dtype=np.float32))

    rng = np.random.default_rng(0)
    obs = rng.uniform(-3, 3, (12, 14)).astype(np.float32)
    actions = rng.integers(0, 5, 12)
    rec = agent.reconstruct(obs, actions)
    assert rec.action_probs.shape == (12, 3, 5)
    assert np.allclose(rec.action_probs.sum(-1), 1.0, atol=1e-5)
    assert rec.actions.shape == (12, 3)
    assert np.array_equal(rec.actions, rec.action_probs.argmax(-1))
    assert rec.observations.shape == (12, 3, 14)
    # Causal: the reconstruction of step t depends only on steps up to t.
    prefix = agent.reconstruct(obs[:5], actions[:5])
    assert np.allclose(prefix.action_probs, rec.action_probs[:5], atol=1e-6)
    with pytest.raises(ValueError):
        agent.reconstruct(obs, actions[:3])


@torch.no_grad()
def _play_both_ways(agents: list[Agent], obs: np.ndarray, act):
    """Actions and GRU states of `agents` on (T, N, 14) observations, as `play_episodes` plays
    them (agent j on the worlds j, j + len(agents), ...)."""
    n = obs.shape[1]
    agents = agents[:n]
    rows = [np.arange(j, n, len(agents)) for j in range(len(agents))]
    for agent, r in zip(agents, rows, strict=True):
        agent.reset(len(r), seed=3)
    taken = np.zeros(obs.shape[:2], dtype=np.int64)
    states = []
    for o in obs:
        for agent, r in zip(agents, rows, strict=True):
            taken[len(states), r] = act(agent, o[r])
        states.append(torch.cat([agent._state for agent in agents], dim=1).clone())
    return taken, torch.stack(states)


@pytest.mark.parametrize("greedy", [True, False])
@pytest.mark.parametrize("config", [TINY_MODEL, ModelConfig()], ids=["tiny", "shipped-size"])
def test_agent_act_is_the_plain_module_step_bit_for_bit(greedy, config):
    agents = [Agent(*build_models(config, seed=s), greedy=greedy, seed=s) for s in range(3)]
    rng = np.random.default_rng(8)
    for n in (1, 4, 7):
        obs = np.stack([_awkward_observations(rng, n) for _ in range(12)])
        new = _play_both_ways(agents, obs, Agent.act)
        old = _play_both_ways(agents, obs, reference_act)
        assert np.array_equal(new[0], old[0])
        assert new[1].numpy().tobytes() == old[1].numpy().tobytes()


def test_an_agent_brought_up_to_date_late_acts_and_remembers_as_one_that_read_every_step():
    # `act_in` and `remember` as the step-level player uses them: an agent's memory of a world
    # caught up (one GRU call over the missed steps) only when it is about to act there.
    every, late = (Agent(*build_models(ModelConfig(), seed=1)) for _ in range(2))
    rng = np.random.default_rng(11)
    n, steps = 9, 30
    obs = np.stack([_awkward_observations(rng, n) for _ in range(steps)])
    every.reset(n)
    late.reset(n)
    prev = np.full((steps + 1, n), -1)  # prev[t]: the action taken before step t
    read = np.zeros(n, dtype=np.int64)  # the step each world's memory reads next in `late`

    def catch_up(rows: np.ndarray, t: int) -> None:
        for start in np.unique(read[rows]).tolist():
            behind = rows[read[rows] == start]
            if start < t:
                late.remember(behind, obs[start:t, behind], prev[start:t, behind])
        read[rows] = t

    for t in range(steps):
        prev[t + 1] = every.act(obs[t])
        mine = np.flatnonzero(rng.random(n) < 0.3)
        if len(mine):
            catch_up(mine, t)
            acted = late.act_in(mine, obs[t, mine], prev[t, mine])
            assert np.array_equal(acted, prev[t + 1, mine])
            read[mine] = t + 1
    assert read.min() < steps - 1  # some worlds are far behind
    catch_up(np.arange(n), steps)
    assert late._state.numpy().tobytes() == every._state.numpy().tobytes()
    with pytest.raises(ValueError, match="greedy"):
        Agent(*build_models(TINY_MODEL), greedy=False).act_in(mine, obs[0, mine], prev[0, mine])


def test_agent_act_reads_the_observations_anew_when_an_array_is_rewritten():
    agents = [Agent(*build_models(TINY_MODEL, seed=s)) for s in range(2)]
    twins = [Agent(*build_models(TINY_MODEL, seed=s)) for s in range(2)]
    for a in agents + twins:
        a.reset(5)
    obs = _awkward_observations(np.random.default_rng(1), 5)
    buffer = obs.copy()
    for t in range(6):  # one array, rewritten in place between the steps
        buffer[:] = np.roll(obs, t, axis=0)
        for agent, twin in zip(agents, twins, strict=True):
            assert np.array_equal(agent.act(buffer), reference_act(twin, buffer.copy()))


def test_random_prey_baseline_is_seeded():
    a = episode_returns(random_prey(1), "clockwise", episodes=3, seed=2, num_envs=3)
    b = episode_returns(random_prey(1), "clockwise", episodes=3, seed=2, num_envs=3)
    assert a.shape == (3,) and np.array_equal(a, b)


# --------------------------------------------------------------------------- library


def _library() -> Library:
    return Library({"vertical": _pair(0, "vertical"), "clockwise": _pair(1, "clockwise")},
                   extras={"gaussians": {"P": [[1.0, 2.0]]}})


def test_library_save_load_round_trip(tmp_path):
    library = _library()
    path = save_library(library, tmp_path / "lib")
    manifest = json.loads((path / "manifest.json").read_text())
    assert manifest["format_version"] == FORMAT_VERSION
    assert manifest["world"] == DEFAULT_CONFIG.to_dict()
    assert {"torch", "numpy", "safetensors", "python"} <= set(manifest["package_versions"])
    assert [p["opponent"] for p in manifest["pairs"]] == ["vertical", "clockwise"]
    assert manifest["pairs"][0]["train_config"]["seed"] == 0

    loaded = load_library(path)
    assert loaded.names == library.names
    assert loaded.extras == library.extras
    for name in library.names:
        assert loaded[name].config == library[name].config
        assert loaded[name].training == library[name].training
        assert _states_equal(loaded[name].state_dict(), library[name].state_dict())
        for greedy in (True, False):
            assert np.array_equal(_rollout_actions(library[name].agent(greedy=greedy)),
                                  _rollout_actions(loaded[name].agent(greedy=greedy)))

    # Saving over an existing library replaces it and leaves no temporary folders behind.
    smaller = Library({"vertical": library["vertical"]})
    smaller.save(path)
    assert load_library(path).names == ["vertical"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lib"]
    assert sorted(p.name for p in path.iterdir()) == ["manifest.json", "vertical.safetensors"]


def test_library_saves_are_byte_identical_and_readable_by_others(tmp_path):
    library = _library()
    old_umask = os.umask(0o022)
    try:
        paths = [save_library(library, tmp_path / f"lib{k}") for k in range(4)]
    finally:
        os.umask(old_umask)
    files = sorted(p.name for p in paths[0].iterdir())
    for path in paths[1:]:
        assert sorted(p.name for p in path.iterdir()) == files
        for name in files:
            assert (path / name).read_bytes() == (paths[0] / name).read_bytes(), name
    assert stat.S_IMODE(paths[0].stat().st_mode) == 0o755
    assert {stat.S_IMODE((paths[0] / name).stat().st_mode) for name in files} == {0o644}


def test_saving_never_replaces_what_is_not_a_library(tmp_path):
    library = _library()
    file = tmp_path / "notes.txt"
    file.write_text("keep")
    folder = tmp_path / "work"
    folder.mkdir()
    (folder / "data.csv").write_text("keep")
    for target, what in ((file, "is a file"), (folder, "no manifest.json")):
        with pytest.raises(ValueError, match=what) as info:
            save_library(library, target)
        assert "\n" not in str(info.value)
    assert file.read_text() == "keep"
    assert [p.name for p in folder.iterdir()] == ["data.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "work"]  # no leftovers
    (tmp_path / "empty").mkdir()
    assert load_library(save_library(library, tmp_path / "empty")).names == library.names


def _refused(path: Path, match: str, **kwargs) -> None:
    with pytest.raises(ValueError, match=match) as info:
        load_library(path, **kwargs)
    assert "\n" not in str(info.value)


def _edit_manifest(path: Path, edit) -> None:
    manifest = json.loads((path / "manifest.json").read_text())
    edit(manifest)
    (path / "manifest.json").write_text(json.dumps(manifest))


def test_library_refuses_corrupt_or_mismatched(tmp_path):
    good = save_library(_library(), tmp_path / "good")

    def fresh(name: str) -> Path:
        return save_library(_library(), tmp_path / name)

    _refused(tmp_path / "nowhere", "no manifest.json")
    _refused(good, "different world.*half_size", world=replace(DEFAULT_CONFIG, half_size=2.5))

    path = fresh("json")
    (path / "manifest.json").write_text("{not json")
    _refused(path, "not valid JSON")

    path = fresh("version")
    _edit_manifest(path, lambda m: m.update(format_version=99))
    _refused(path, "format_version 99")

    path = fresh("world")
    _edit_manifest(path, lambda m: m["world"].update(prey_speed=2.0))
    _refused(path, "different world.*prey_speed")

    path = fresh("missing")
    (path / "clockwise.safetensors").unlink()
    _refused(path, "missing weights file clockwise.safetensors")

    path = fresh("truncated")
    data = (path / "vertical.safetensors").read_bytes()
    (path / "vertical.safetensors").write_bytes(data[: len(data) // 2])
    _refused(path, "corrupt")

    path = fresh("garbage")  # unreadable tensors whose checksum was updated to match
    (path / "vertical.safetensors").write_bytes(b"\x00" * 64)
    import hashlib
    digest = hashlib.sha256(b"\x00" * 64).hexdigest()
    _edit_manifest(path, lambda m: m["pairs"][0].update(sha256=digest))
    _refused(path, "unreadable")

    path = fresh("shape")  # readable tensors of the wrong network
    other = replace(TINY, model=replace(TINY_MODEL, latent_dim=5))
    policy, model = build_models(other.model)
    save_library(Library({"vertical": TrainedPair("vertical", policy, model, other)}),
                 tmp_path / "other")
    (path / "vertical.safetensors").write_bytes(
        (tmp_path / "other" / "vertical.safetensors").read_bytes())
    digest = hashlib.sha256((path / "vertical.safetensors").read_bytes()).hexdigest()
    _edit_manifest(path, lambda m: m["pairs"][0].update(sha256=digest))
    _refused(path, "does not fit the networks")

    path = fresh("keys")
    _edit_manifest(path, lambda m: m["pairs"][0].pop("weights"))
    _refused(path, "malformed manifest")

    path = fresh("escape")
    _edit_manifest(path, lambda m: m["pairs"][0].update(weights="../good/vertical.safetensors"))
    _refused(path, "not a plain file name")

    path = fresh("opponent")  # any policy's name loads (a plugin's too); a path does not
    _edit_manifest(path, lambda m: m["pairs"][0].update(opponent="../diagonal"))
    _refused(path, "'../diagonal' is not a policy's name")

    assert load_library(good).names == ["vertical", "clockwise"]


# --------------------------------------------------------------------------- expensive


def test_train_command_writes_a_library_with_its_command(tmp_path, capsys):
    out = tmp_path / "lib"
    assert bayeslab.main(["train", "--out", str(out), "--steps", "1", "--workers", "1"]) == 0
    assert f"wrote the library to {out}" in capsys.readouterr().out
    library = load_library(out)
    assert library.names == list(OPPONENT_NAMES)
    assert library.extras["training"]["command"] == f"bayeslab train --out {out} --seed 0 --steps 1"
    assert not out.with_name("lib.checkpoints").exists()


# --------------------------------------------------------------------------- expensive


@pytest.mark.expensive
def test_short_training_against_vertical_beats_a_random_prey():
    """A minute of training (800k steps) halves a random prey's shortfall from +10."""
    config = TrainConfig(opponent="vertical", seed=0, total_timesteps=800_000)
    pair = train(config, progress=False)
    trained = episode_returns(pair.agent(), "vertical", episodes=128, seed=1).mean()
    baseline = episode_returns(random_prey(0), "vertical", episodes=128, seed=1).mean()
    perfect = 0.1 * DEFAULT_CONFIG.episode_steps
    assert perfect - trained < 0.5 * (perfect - baseline), (trained, baseline)


def test_a_runs_initial_weights_do_not_depend_on_the_callers_thread_count():
    # Orthogonal initialisation's QR rounds differently on 1 and 2 threads at the default sizes,
    # so a Trainer built in a process on 2 threads once began from other weights than the CLI's.
    config = TrainConfig(opponent="vertical", seed=5, num_envs=2, total_timesteps=200)
    before = torch.get_num_threads()
    states = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            trainer = Trainer(config, progress=False)
            assert torch.get_num_threads() == threads  # the caller's count is restored
            states.append([v.clone() for v in [*trainer.policy.state_dict().values(),
                                                *trainer.model.state_dict().values()]])
    finally:
        torch.set_num_threads(before)
    assert all(torch.equal(a, b) for a, b in zip(*states, strict=True))
