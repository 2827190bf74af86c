"""The networks: observation and policy features (numpy, C and modules alike), the seeded
builds, and what each loss reaches."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from learning import agent as agent_module
from learning.losses import a2c_loss, gae, vae_loss
from learning.networks import (
    FEATURE_DIM,
    POLICY_FEATURE_DIM,
    ModelConfig,
    ObservationFeatures,
    OpponentModel,
    PolicyFeatures,
    build_models,
)
from sim.actions import N_ACTIONS
from sim.config import DEFAULT_CONFIG
from tests.tiny import TINY_MODEL, awkward_observations, states_equal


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


@pytest.mark.parametrize("half_size", [DEFAULT_CONFIG.half_size, 3.0])
def test_numpy_features_are_the_modules_features_bit_for_bit(half_size):
    world = replace(DEFAULT_CONFIG, half_size=half_size, mask_value=-half_size - 1)
    rng = np.random.default_rng(4)
    base, policy = ObservationFeatures(world), PolicyFeatures(world)
    for n in (1, 2, 3, 5, 6, 17, 64, 300):
        for _ in range(20 if n < 100 else 2):
            obs = awkward_observations(rng, n, world)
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
            obs = awkward_observations(rng, n, world)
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
                plain_policy = agent_module.policy_features(policy, obs)
            assert plain_policy.numpy().tobytes() == expected.numpy().tobytes()
            assert plain[0].numpy().tobytes() == inputs.numpy().tobytes()
            assert plain[1].numpy().tobytes() == features.numpy().tobytes()
            assert (agent_module.policy_features(policy, obs).numpy().tobytes()
                    == expected.numpy().tobytes())
    with pytest.raises(ValueError, match="observations"):  # never a read past the rows
        agent_module._inputs_in_c(half_size, policy.features.reach, obs[:, :13], prev)


def test_build_models_is_seeded_and_leaves_global_rng_alone():
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    p1, m1 = build_models(TINY_MODEL, seed=7)
    assert torch.equal(before, torch.random.get_rng_state())
    p2, m2 = build_models(TINY_MODEL, seed=7)
    p3, _ = build_models(TINY_MODEL, seed=8)
    assert states_equal(p1.state_dict(), p2.state_dict())
    assert states_equal(m1.state_dict(), m2.state_dict())
    assert not states_equal(p1.state_dict(), p3.state_dict())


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
