"""An opponent plugin: predators that lie in wait by the obstacles and charge a prey that comes
near. Not one of the paper's four; an example of a policy of your own.

    bayeslab demo --opponent-plugin examples/ambush.py
    bayeslab train --opponent-plugin examples/ambush.py --opponents vertical horizontal \\
        clockwise counterclockwise ambush --reuse learning/default_library --out lib5
    bayeslab offline --opponent-plugin examples/ambush.py --library lib5 --out runs/offline5
    bayeslab evaluate --opponent-plugin examples/ambush.py --library lib5 --out runs/evaluate5

Predator k keeps a post beside obstacle k % 2: just off its surface, in the direction from the
obstacle towards the arena's centre turned by k * 120 degrees, and walks there along the
longer axis of the way left (standby once within `POST_TOLERANCE`). A prey closer than
`CHARGE_RADIUS` is charged instead, along the longer axis of the offset to it. As the paper's
four, each predator replaces its move by a uniformly random one with probability
`RANDOM_MOVE`, so it is a `ScriptedTeam` and the ideal observer knows its move probabilities.
It reads positions only (the prey's, its own, the obstacles'), never velocities.
"""

from __future__ import annotations

import numpy as np

from sim.actions import STANDBY
from sim.config import WorldConfig
from sim.opponents import PredatorView, ScriptedTeam, longer_axis_move, register_opponent

CHARGE_RADIUS = 1.5
"""A predator charges a prey closer than this (m); it waits at its post otherwise."""
POST_GAP = 0.1
"""Gap between a predator at its post and its obstacle's surface (m)."""
POST_TOLERANCE = 0.15
"""A predator this close to its post (m) stands by."""
RANDOM_MOVE = 0.05
"""Probability of a uniformly random move instead (as the paper's greedy types)."""


def posts(obstacles: np.ndarray, config: WorldConfig) -> np.ndarray:
    """(..., 3, 2) each predator's post, from (..., 2, 2) obstacle positions."""
    k = np.arange(3)
    centre = obstacles[..., k % 2, :]  # (..., 3, 2)
    angle = np.arctan2(-centre[..., 1], -centre[..., 0]) + k * (2 * np.pi / 3)
    reach = config.obstacle_radius + config.agent_radius + POST_GAP
    return centre + reach * np.stack([np.cos(angle), np.sin(angle)], axis=-1)


@register_opponent
class Ambush(ScriptedTeam):
    """Lie in wait by the obstacles; charge a prey within `CHARGE_RADIUS`."""

    name = "ambush"

    def random_move_probability(self, config: WorldConfig) -> float:
        return RANDOM_MOVE

    def choose(self, view: PredatorView, config: WorldConfig) -> np.ndarray:
        to_prey = view.offsets
        to_post = posts(view.obstacles, config) - view.positions[..., 1:, :]
        waiting = np.where(np.linalg.norm(to_post, axis=-1) < POST_TOLERANCE, STANDBY,
                           longer_axis_move(to_post))
        near = np.linalg.norm(to_prey, axis=-1) < CHARGE_RADIUS
        return np.where(near, longer_axis_move(to_prey), waiting)
