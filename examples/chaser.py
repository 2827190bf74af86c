"""An opponent plugin: predators that close the longer axis to the prey first (the axis of
the larger distance, unlike the paper's `vertical` and `horizontal`, which keep one axis
first). A second example of a policy of your own, and a novel opponent close to the library's
greedy types: half of its moves are `vertical`'s, half `horizontal`'s.

    bayeslab evaluate --opponent-plugin examples/chaser.py --opponent-plugin examples/ambush.py \\
        --novel chaser,ambush --out runs/novel

Each predator replaces its move by a uniformly random one with probability `RANDOM_MOVE`
(a `ScriptedTeam`, so the ideal observer knows its move probabilities). It reads positions only.
"""

from __future__ import annotations

import numpy as np

from sim.config import WorldConfig
from sim.opponents import PredatorView, ScriptedTeam, longer_axis_move, register_opponent

RANDOM_MOVE = 0.05
"""Probability of a uniformly random move instead (as the paper's greedy types)."""


@register_opponent
class Chaser(ScriptedTeam):
    """Close the longer axis to the prey first."""

    name = "chaser"

    def random_move_probability(self, config: WorldConfig) -> float:
        return RANDOM_MOVE

    def choose(self, view: PredatorView, config: WorldConfig) -> np.ndarray:
        return longer_axis_move(view.offsets)
