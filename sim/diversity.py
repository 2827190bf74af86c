"""How different the predator teams are: the diversity measure of OMIS (Jing et al., 2024).

For two teams i and j, the divergence is the mean, over the states of one shared set of
episodes and over the three predators, of the KL divergence of their move distributions:

    D(i, j) = mean_{s, k} sum_a P_i(a | s, k) log(P_i(a | s, k) / P_j(a | s, k)),

with P from each team's `Opponent.move_probabilities` (noise integrated out). The states are
every step of `episodes` episodes against each team in turn, a prey moving uniformly at random,
pooled: every team is scored on the states that every team leads to. A probability is floored
at `FLOOR` before the logarithm, so a move one team never makes costs a large but finite
divergence. OMIS reports the share of ordered pairs i != j with D(i, j) > 1.0.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sim.actions import N_ACTIONS
from sim.config import WorldConfig
from sim.opponents import OPPONENTS, PredatorView
from sim.vector import VectorPredatorPrey

FLOOR = 1e-12
"""The least probability a move is given before the logarithm."""

THRESHOLD = 1.0
"""OMIS's threshold of a diverse pair, in nats."""


def shared_states(names: Sequence[str], config: WorldConfig, episodes: int,
                  seed: int) -> PredatorView:
    """The true state at every step of `episodes` episodes against each team of `names`, a
    prey moving uniformly at random: positions (S, 4, 2) and obstacles (S, 2, 2), S = the
    number of teams x episodes x steps. Layouts and the prey's moves come from `seed`."""
    worlds = [name for name in names for _ in range(episodes)]
    vec = VectorPredatorPrey(len(worlds), config=config)
    vec.reset(seed=[seed * 1_000_003 + w for w in range(len(worlds))],
              options={"opponent": worlds})
    prey = np.random.default_rng(seed)
    positions, obstacles = [], []
    for _ in range(config.episode_steps):
        positions.append(vec.batch.agent_positions.copy())
        obstacles.append(vec.batch.obstacle_positions.copy())
        vec.step(prey.integers(N_ACTIONS, size=len(worlds)))
    return PredatorView(np.concatenate(positions), np.concatenate(obstacles))


def move_distributions(names: Sequence[str], view: PredatorView,
                       config: WorldConfig) -> np.ndarray:
    """(n_teams, S, 3, 5) every team's move probabilities at every state of `view`.

    Raises:
        ValueError: a team that does not state its move probabilities (naming it).
    """
    return np.stack([OPPONENTS[name].move_probabilities(view, config) for name in names])


def divergence_matrix(probabilities: np.ndarray, floor: float = FLOOR) -> np.ndarray:
    """(n, n) D(i, j) of (n, S, 3, 5) move probabilities (the module's equation)."""
    log_p = np.log(np.maximum(probabilities, floor))
    n = len(probabilities)
    out = np.zeros((n, n))
    for i in range(n):
        kl = (probabilities[i][None] * (log_p[i][None] - log_p)).sum(axis=-1)  # (n, S, 3)
        out[i] = kl.reshape(n, -1).mean(axis=1)
    return out


def share_above(matrix: np.ndarray, threshold: float = THRESHOLD) -> float:
    """The share of ordered pairs i != j whose divergence exceeds `threshold`."""
    off = ~np.eye(len(matrix), dtype=bool)
    return float((matrix[off] > threshold).mean())
