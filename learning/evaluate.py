"""Playing preys against the scripted predators: episodic rewards of a policy or a random prey."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from learning.agent import Agent
from learning.infra.processes import torch_threads
from sim.config import DEFAULT_CONFIG, WorldConfig
from sim.opponents import seed_key
from sim.vector import VectorPredatorPrey

_EVAL = 7  # spawn-key branch of evaluation world seeds (training uses other branches)


def evaluation_seeds(seed: int, opponent: str, episodes: int) -> list[int]:
    """World seeds of `episodes` evaluation episodes against `opponent` (disjoint branch of the
    seed tree from training's)."""
    sequence = np.random.SeedSequence(seed, spawn_key=(_EVAL, seed_key(opponent)))
    return [int(s) for s in sequence.generate_state(episodes, np.uint32)]


@torch_threads(1)
def episode_returns(
    agent: Agent | Callable[[np.ndarray], np.ndarray],
    opponent: str,
    *,
    episodes: int = 64,
    seed: int = 0,
    num_envs: int = 64,
    world: WorldConfig = DEFAULT_CONFIG,
) -> np.ndarray:
    """Episodic rewards of a prey against one predator policy.

    Args:
        agent: an `Agent` (reset per batch of episodes), or any function (N, 14) obs -> (N,)
            actions.
        opponent: the predators' policy.
        episodes: number of episodes.
        seed: seed of the world layouts (`evaluation_seeds`).
        num_envs: worlds played at once.
        world: the world's constants.

    Returns:
        (episodes,) float64 episodic rewards, in the order of `evaluation_seeds`.
    """
    seeds = evaluation_seeds(seed, opponent, episodes)
    out = []
    for start in range(0, episodes, num_envs):
        chunk = seeds[start:start + num_envs]
        envs = VectorPredatorPrey(len(chunk), opponent=opponent, config=world)
        obs, _ = envs.reset(seed=chunk)
        if isinstance(agent, Agent):
            agent.reset(len(chunk))
        total = np.zeros(len(chunk))
        for _ in range(world.episode_steps):
            obs, rewards, _, _, _ = envs.step(agent.act(obs) if isinstance(agent, Agent)
                                              else agent(obs))
            total += rewards
        out.append(total)
    return np.concatenate(out)


def random_prey(seed: int = 0) -> Callable[[np.ndarray], np.ndarray]:
    """A uniformly random prey (the baseline), drawing from its own seeded generator."""
    rng = np.random.default_rng(seed)
    return lambda obs: rng.integers(0, 5, size=len(obs))
