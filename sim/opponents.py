"""The paper's four scripted predator policies (section 4.1), vectorised over worlds.

All three predators of a world share one policy. A policy maps the prey's position, the predators'
positions and a block of uniform noise drawn from the world's own generator to one action per
predator; it never draws random numbers itself, so the same noise gives the same actions.

Actions: 0 up, 1 right, 2 down, 3 left, 4 standby (`sim.actions`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from sim.actions import DOWN, LEFT, N_ACTIONS, RIGHT, UP
from sim.config import WorldConfig

# (offsets (..., 2) from each predator to the prey, noise (..., 2), config) -> actions
OpponentPolicy = Callable[[np.ndarray, np.ndarray, WorldConfig], np.ndarray]

NOISE_PER_PREDATOR = 2  # uniforms per predator per step: [0] act randomly?, [1] which action


def _with_noise(actions: np.ndarray, noise: np.ndarray, p_random: float) -> np.ndarray:
    """Replace each action by a uniformly random one (standby included) with prob. p_random."""
    random_action = (noise[..., 1] * N_ACTIONS).astype(np.int64)
    return np.where(noise[..., 0] < p_random, random_action, actions)


_AXIS_MOVES = np.array([DOWN, UP, LEFT, RIGHT])  # [2 * horizontal + towards positive]


def _axis_action(dx: np.ndarray, dy: np.ndarray, horizontal: np.ndarray) -> np.ndarray:
    """Move along x (right/left by the sign of dx) where `horizontal`, else along y."""
    return _AXIS_MOVES[horizontal * 2 + (np.where(horizontal, dx, dy) > 0)]


def vertical(offsets: np.ndarray, noise: np.ndarray, config: WorldConfig) -> np.ndarray:
    """tau_1, vertical-priority pursuit: close the vertical distance first, by moving up or down;
    once it is below `align_threshold`, move left or right towards the prey."""
    dx, dy = offsets[..., 0], offsets[..., 1]
    actions = _axis_action(dx, dy, np.abs(dy) <= config.align_threshold)
    return _with_noise(actions, noise, config.greedy_noise)


def horizontal(offsets: np.ndarray, noise: np.ndarray, config: WorldConfig) -> np.ndarray:
    """tau_2, horizontal-priority pursuit: close the horizontal distance first, by moving left or
    right; once it is below `align_threshold`, move up or down towards the prey."""
    dx, dy = offsets[..., 0], offsets[..., 1]
    actions = _axis_action(dx, dy, np.abs(dx) > config.align_threshold)
    return _with_noise(actions, noise, config.greedy_noise)


def _circling(
    offsets: np.ndarray, noise: np.ndarray, config: WorldConfig, sign: float
) -> np.ndarray:
    # Heading: the line to the prey turned by the circling angle; the closest of the four moves.
    angle = sign * math.radians(config.circling_angle_deg)
    c, s = math.cos(angle), math.sin(angle)
    dx, dy = offsets[..., 0], offsets[..., 1]
    hx, hy = c * dx - s * dy, s * dx + c * dy
    actions = _axis_action(hx, hy, np.abs(hx) > np.abs(hy))
    return _with_noise(actions, noise, config.circling_noise)


def clockwise(offsets: np.ndarray, noise: np.ndarray, config: WorldConfig) -> np.ndarray:
    """tau_3, clockwise pursuit: spiral in on the prey while orbiting it clockwise, so that a
    predator's moves come in the sequence right, down, left, up. Takes a random action with
    probability `circling_noise`, so it is more random than tau_1 and tau_2."""
    return _circling(offsets, noise, config, +1.0)


def counterclockwise(offsets: np.ndarray, noise: np.ndarray, config: WorldConfig) -> np.ndarray:
    """tau_4, counterclockwise pursuit: as tau_3, orbiting the other way, so that the moves come
    in the sequence left, down, right, up."""
    return _circling(offsets, noise, config, -1.0)


OPPONENTS: dict[str, OpponentPolicy] = {
    "vertical": vertical,
    "horizontal": horizontal,
    "clockwise": clockwise,
    "counterclockwise": counterclockwise,
}
"""The opponent library T, in the paper's order tau_1..tau_4."""

OPPONENT_NAMES: tuple[str, ...] = tuple(OPPONENTS)

_RANDOM_MOVE = {"vertical": "greedy_noise", "horizontal": "greedy_noise",
                "clockwise": "circling_noise", "counterclockwise": "circling_noise"}


def random_move_probability(name: str, config: WorldConfig) -> float:
    """The probability that a predator of policy `name` replaces its move by a uniformly random
    one (what `_with_noise` is given): `greedy_noise` or `circling_noise`."""
    opponent_index(name)  # a clear error for an unknown name
    return float(getattr(config, _RANDOM_MOVE[name]))


def opponent_index(name: str) -> int:
    """Index of a policy in `OPPONENT_NAMES`; a clear ValueError for an unknown name."""
    try:
        return OPPONENT_NAMES.index(name)
    except ValueError:
        known = ", ".join(OPPONENT_NAMES)
        raise ValueError(f"unknown opponent policy {name!r}; known: {known}") from None


def predator_actions(
    opponent: np.ndarray | int, offsets: np.ndarray, noise: np.ndarray, config: WorldConfig
) -> np.ndarray:
    """Actions of every predator of every world.

    Args:
        opponent: (N,) index into `OPPONENT_NAMES` of each world's policy, or one int for all.
        offsets: (N, 3, 2) prey position minus each predator's position (m).
        noise: (N, 3, NOISE_PER_PREDATOR) uniforms in [0, 1) for this step.
        config: the world's constants.

    Returns:
        (N, 3) int64 actions.
    """
    if isinstance(opponent, int):
        return OPPONENTS[OPPONENT_NAMES[opponent]](offsets, noise, config)
    actions = np.empty(offsets.shape[:2], dtype=np.int64)
    for k in np.unique(opponent).tolist():
        rows = opponent == k
        actions[rows] = OPPONENTS[OPPONENT_NAMES[k]](offsets[rows], noise[rows], config)
    return actions
