"""The ideal observer's move model: the scripted predators' exact move probabilities.

A reference, like `oracle`: it reads the world's code (`sim.opponents`), which no detector may.
Given what the prey sees in o_t (its own position, a seen predator's, the obstacles), type tau's
policy picks one move deterministically and replaces it by a uniformly random move (standby
included) with probability eps_tau (`greedy_noise` or `circling_noise` for the paper's four;
`sim.opponents.ScriptedTeam`), so
    P_tau(a | o_t) = (1 - eps_tau) [a = tau(o_t)] + eps_tau / 5.
Scored on the synced planning world's predictions (`detection.planning`), this is the exact
likelihood of the predator moves the prey saw, up to the float32 rounding of its observations.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sim.config import WorldConfig
from sim.opponents import PredatorView, opponent
from sim.scenario import PREY_POSITION, obstacle_positions, predator_positions


def move_probabilities(obs: np.ndarray, names: Sequence[str], config: WorldConfig) -> np.ndarray:
    """(n_types, ..., 3, 5) P_tau(a | o) of every predator's move, from (..., 14) observations
    (rows of unseen predators are meaningless and must be masked by the caller).

    Args:
        names: the types, as registered in `sim.opponents.OPPONENTS`; each must state its
            move probabilities (`Opponent.move_probabilities`), as the scripted teams do.
    """
    obs = np.asarray(obs, dtype=np.float64)
    positions = np.concatenate([obs[..., None, PREY_POSITION], predator_positions(obs)], axis=-2)
    view = PredatorView(positions, obstacle_positions(obs))
    return np.stack([opponent(name).move_probabilities(view, config) for name in names])
