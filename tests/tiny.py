"""Tiny training configs and helpers shared by the tests of the offline stage."""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np
import torch

from learning.agent import Agent
from learning.config import TrainConfig
from learning.library import TrainedPair
from learning.networks import ModelConfig, build_models
from learning.train import Trainer
from sim.config import DEFAULT_CONFIG
from sim.vector import VectorPredatorPrey

TINY_MODEL = ModelConfig(policy_hidden=16, embed_dim=16, encoder_hidden=16, latent_dim=4,
                         decoder_hidden=16)
TINY = TrainConfig(opponent="vertical", seed=3, num_envs=4, total_timesteps=4 * 100 * 2,
                   rollout_steps=50, mmd_samples=64, model=TINY_MODEL)
"""Two batches of four 100-step episodes with tiny networks: well under a second."""


def states_equal(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def curve(trainer: Trainer) -> list[dict[str, float]]:
    """The learning curve without its wall-clock column."""
    return [{k: v for k, v in asdict(h).items() if k != "wall_s"} for h in trainer.history]


def tiny_pair(seed: int = 0, opponent: str = "vertical") -> TrainedPair:
    config = replace(TINY, opponent=opponent, seed=seed)
    policy, model = build_models(config.model, seed=seed)
    return TrainedPair(opponent, policy.eval(), model.eval(), config, {"note": "untrained"})


def rollout_actions(agent: Agent, seed: int = 11, n: int = 3, steps: int = 30) -> np.ndarray:
    envs = VectorPredatorPrey(n, opponent="clockwise")
    obs, _ = envs.reset(seed=seed)
    agent.reset(n, seed=5)
    out = []
    for _ in range(steps):
        actions = agent.act(obs)
        out.append(actions)
        obs, *_ = envs.step(actions)
    return np.stack(out)


def awkward_observations(rng: np.random.Generator, n: int, world=DEFAULT_CONFIG) -> np.ndarray:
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
