"""The discrete action set shared by the prey and the predators."""

from __future__ import annotations

import numpy as np

UP, RIGHT, DOWN, LEFT, STANDBY = range(5)
ACTION_NAMES = ("up", "right", "down", "left", "standby")
N_ACTIONS = len(ACTION_NAMES)

# Unit direction of each action; standby commands zero velocity.
DIRECTIONS = np.array([[0.0, 1.0], [1.0, 0.0], [0.0, -1.0], [-1.0, 0.0], [0.0, 0.0]])
