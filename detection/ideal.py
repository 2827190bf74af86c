"""The ideal observer's move model: the scripted predators' exact move probabilities.

A reference, like `oracle`: it reads the world's code (`sim.opponents`), which no detector may.
Given what the prey sees in o_t (its own position and a seen predator's), type tau's policy
picks one move deterministically and replaces it by a uniformly random move (standby included)
with probability eps_tau (`greedy_noise` or `circling_noise`), so
    P_tau(a | o_t) = (1 - eps_tau) [a = tau(o_t)] + eps_tau / 5.
Scored on the synced planning world's predictions (`detection.planning`), this is the exact
likelihood of the predator moves the prey saw, up to the float32 rounding of its observations.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sim.actions import N_ACTIONS
from sim.config import WorldConfig
from sim.opponents import NOISE_PER_PREDATOR, OPPONENTS, random_move_probability
from sim.scenario import PREY_POSITION, predator_positions


def move_probabilities(obs: np.ndarray, names: Sequence[str], config: WorldConfig) -> np.ndarray:
    """(n_types, ..., 3, 5) P_tau(a | o) of every predator's move, from (..., 14) observations
    (rows of unseen predators are meaningless and must be masked by the caller).

    Args:
        names: the types, as named in `sim.opponents.OPPONENTS`.
    """
    obs = np.asarray(obs, dtype=np.float64)
    offsets = obs[..., None, PREY_POSITION] - predator_positions(obs)
    never_random = np.ones((*offsets.shape[:-1], NOISE_PER_PREDATOR))
    out = []
    for name in names:
        if name not in OPPONENTS:
            raise ValueError(f"the ideal observer knows the scripted policies only, not {name!r}")
        eps = random_move_probability(name, config)
        chosen = OPPONENTS[name](offsets, never_random, config)
        p = np.full((*chosen.shape, N_ACTIONS), eps / N_ACTIONS)
        np.put_along_axis(p, chosen[..., None], 1.0 - eps + eps / N_ACTIONS, axis=-1)
        out.append(p)
    return np.stack(out)
