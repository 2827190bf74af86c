"""The discrete action set shared by the prey and the predators."""

from __future__ import annotations

import numpy as np

UP, RIGHT, DOWN, LEFT, STANDBY = range(5)
ACTION_NAMES = ("up", "right", "down", "left", "standby")
N_ACTIONS = len(ACTION_NAMES)

# Unit direction of each action; standby commands zero velocity.
DIRECTIONS = np.array([[0.0, 1.0], [1.0, 0.0], [0.0, -1.0], [-1.0, 0.0], [0.0, 0.0]])


def as_actions(actions: object, shape: tuple[int, ...]) -> np.ndarray:
    """`actions` as an int64 array of `shape`, each in [0, N_ACTIONS).

    Raises:
        ValueError: one line, for a wrong shape, a non-integer or an out-of-range action (numpy
            would otherwise truncate 1.5 to 1 and read -1 as standby).
    """
    array = np.asarray(actions)
    if array.shape != shape:
        raise ValueError(f"expected actions of shape {shape}, got {array.shape}")
    if array.dtype.kind not in "iu":
        raise ValueError(f"actions must be integers, got dtype {array.dtype}")
    if array.size and (array.min() < 0 or array.max() >= N_ACTIONS):
        raise ValueError(f"actions must lie in 0..{N_ACTIONS - 1}, got {array.tolist()}")
    return array.astype(np.int64, copy=False)


def as_action(action: object) -> int:
    """One action as an int in [0, N_ACTIONS), checked as `as_actions` checks a batch (and with
    its errors), without NumPy for an int in range."""
    if isinstance(action, int | np.integer) and not isinstance(action, bool) and (
            0 <= action < N_ACTIONS):
        return int(action)
    return int(as_actions([action], (1,))[0])
