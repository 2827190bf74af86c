"""The scenario rules on top of the physics: start layout, commands, reward and what the prey sees.

Pure functions over arrays with a leading world axis N, so one env and many share every line.
"""

from __future__ import annotations

import functools
import operator
from typing import TypeVar

import numpy as np
from gymnasium import spaces

from sim.actions import DIRECTIONS
from sim.config import WorldConfig
from sim.physics import N_AGENTS, N_OBSTACLES, N_PREDATORS

OBS_DIM = 14
"""Length of the prey's observation: the four named slices below, in this order (the table of
`sim.env.PredatorPreyEnv`). Slice an observation with these names, never with literal indices."""

PREY_POSITION = slice(0, 2)
"""The prey's own position x, y (m)."""
PREY_VELOCITY = slice(2, 4)
"""The prey's own velocity x, y (m/s): its body's velocity after the last step, contacts
included, capped at `max_speed` (zero after a reset)."""
PREDATORS = slice(4, 10)
"""Predators 0-2 positions x0, y0, x1, y1, x2, y2 (m), in index order; both coordinates of a
predator farther than `vision_radius` from the prey are `mask_value` (see `predator_positions`)."""
OBSTACLES = slice(10, 14)
"""Obstacles 0-1 positions x0, y0, x1, y1 (m), always given (see `obstacle_positions`)."""


_Array = TypeVar("_Array")  # a numpy array or a torch tensor: both slice and reshape alike


def predator_positions(obs: _Array) -> _Array:
    """(..., 3, 2) the predators' positions (mask_value where unseen) of (..., 14) observations,
    a numpy array or a torch tensor (the numbers as they are: no copy where a view will do)."""
    return obs[..., PREDATORS].reshape(*obs.shape[:-1], N_PREDATORS, 2)


def obstacle_positions(obs: _Array) -> _Array:
    """(..., 2, 2) the obstacles' positions of (..., 14) observations (array or tensor)."""
    return obs[..., OBSTACLES].reshape(*obs.shape[:-1], N_OBSTACLES, 2)


REWARD_TABLE = np.array([0.1, -1.0, -5.0, -10.0])
"""Prey reward for 0, 1, 2 and 3 predators in contact during the step (paper, section 4.1)."""


def observation_space(config: WorldConfig) -> spaces.Box:
    """The prey's 14 observation numbers (see `sim.env.PredatorPreyEnv` for the table)."""
    bound = max(config.half_size, abs(config.mask_value))
    high = np.full(OBS_DIM, bound, dtype=np.float32)
    high[PREY_VELOCITY] = config.max_speed
    return spaces.Box(-high, high, dtype=np.float32)


PLACEMENT_TRIES = 10_000
"""Uniform draws a body gets before its layout counts as impossible. Each body of the default
world is accepted with probability above 1/2, so no reset of it ever comes near the bound."""

_BODY_NAMES = ("obstacle 0", "obstacle 1", "the prey", "predator 0", "predator 1", "predator 2")


def sample_layout(rng: np.random.Generator, config: WorldConfig) -> tuple[np.ndarray, np.ndarray]:
    """Random non-overlapping start positions, by rejection from uniform draws of `rng`.

    Obstacles come first, then the prey, then the predators, each at least `spawn_gap` from every
    body already placed and from the walls, and predators at least `spawn_prey_clearance` from
    the prey.

    Returns:
        (4, 2) agent positions (prey, predators 0-2) and (2, 2) obstacle positions (m).

    Raises:
        ValueError: one line, when a body finds no place in `PLACEMENT_TRIES` draws (the arena is
            too small for the radii, gaps and clearance).
    """
    radii = [config.obstacle_radius] * N_OBSTACLES + [config.agent_radius] * N_AGENTS
    # In Python floats: the same operations as NumPy's on 2-vectors (p - q, then d @ d as
    # d0 * d0 + d1 * d1), at a fraction of the cost; the draws are the same calls.
    placed: list[tuple[float, float]] = []
    for k, r in enumerate(radii):
        limit = config.half_size - r - config.spawn_gap
        for _ in range(PLACEMENT_TRIES):
            x, y = rng.uniform(-limit, limit, size=2).tolist()
            for j, (qx, qy) in enumerate(placed):
                gap = config.spawn_gap
                if j == N_OBSTACLES and k > N_OBSTACLES:  # a predator against the prey
                    gap = config.spawn_prey_clearance
                dx, dy = x - qx, y - qy
                if dx * dx + dy * dy < (r + radii[j] + gap) ** 2:
                    break
            else:
                placed.append((x, y))
                break
        else:
            raise ValueError(f"no room for {_BODY_NAMES[k]} after {PLACEMENT_TRIES} draws: the "
                             f"arena (half_size {config.half_size}) is too small for the radii, "
                             f"spawn_gap and spawn_prey_clearance")
    layout = np.array(placed)
    return layout[N_OBSTACLES:], layout[:N_OBSTACLES]


def target_velocities(
    prey_action: np.ndarray, predator_action: np.ndarray, config: WorldConfig
) -> np.ndarray:
    """(N, 4, 2) commanded velocities from (N,) prey and (N, 3) predator actions (m/s)."""
    actions = np.concatenate([prey_action[:, None], predator_action], axis=1)
    return DIRECTIONS[actions] * _speeds(config)


@functools.cache
def _speeds(config: WorldConfig) -> np.ndarray:
    """(4, 1) each agent's speed, to scale the unit directions of its action."""
    return np.array([[config.prey_speed]] + [[config.predator_speed]] * N_PREDATORS)


_DIRECTION_LIST = DIRECTIONS.tolist()


def target_velocities_one(
    prey_action: int, predator_action: list[int], config: WorldConfig
) -> list[list[float]]:
    """`target_velocities` of one world, in Python floats (the same bits): 4 [vx, vy]."""
    targets = []
    for k, action in enumerate((prey_action, *predator_action)):
        speed = config.predator_speed if k else config.prey_speed
        x, y = _DIRECTION_LIST[action]
        targets.append([x * speed, y * speed])
    return targets


def rewards(collisions: np.ndarray) -> np.ndarray:
    """(N,) prey rewards from (N, 3) bool: which predators touched the prey this step."""
    return REWARD_TABLE[collisions.sum(axis=1)]


_REWARD_LIST = REWARD_TABLE.tolist()


def reward_one(collisions: list[bool]) -> float:
    """`rewards` of one world."""
    return _REWARD_LIST[sum(collisions)]


def vision(agent_positions: np.ndarray, config: WorldConfig) -> np.ndarray:
    """(N, 3) bool: which predators lie within the prey's vision radius (centre to centre)."""
    d = agent_positions[:, 1:] - agent_positions[:, :1]
    return (d * d).sum(axis=2) <= config.vision_radius**2


def vision_one(flat: list[float], config: WorldConfig) -> list[bool]:
    """`vision` of one world whose positions are flat [x_prey, y_prey, x_0, y_0, ...], in Python
    floats (the same bits: each distance is dx * dx + dy * dy in float64, as NumPy's sum)."""
    x, y, r2 = flat[0], flat[1], config.vision_radius**2
    seen = []
    for k in (2, 4, 6):
        dx, dy = flat[k] - x, flat[k + 1] - y
        seen.append(dx * dx + dy * dy <= r2)
    return seen


def observe(
    agent_positions: np.ndarray,
    prey_velocity: np.ndarray,
    obstacle_positions: np.ndarray,
    seen: np.ndarray,
    config: WorldConfig,
) -> np.ndarray:
    """(N, 14) float32 prey observations; unseen predators' coordinates become `mask_value`."""
    n = len(agent_positions)
    obs = np.empty((n, OBS_DIM), dtype=np.float32)
    obs[:, PREY_POSITION] = agent_positions[:, 0]
    obs[:, PREY_VELOCITY] = prey_velocity
    predators = np.where(seen[:, :, None], agent_positions[:, 1:], config.mask_value)
    obs[:, PREDATORS] = predators.reshape(n, 2 * N_PREDATORS)
    obs[:, OBSTACLES] = obstacle_positions.reshape(n, 2 * N_OBSTACLES)
    return obs


_FLOAT32 = np.dtype(np.float32)  # a dtype, not a type: NumPy skips a conversion per call


def observe_one(
    flat: list[float], obstacles: list[float], seen: list[bool], config: WorldConfig
) -> np.ndarray:
    """`observe` of one world from lists: `flat` as `PhysicsWorld.step` returns it (positions as
    in `vision_one`, then the prey's velocity), obstacles [x0, y0, x1, y1]. (14,) float32, each
    float64 rounded once to float32, as there."""
    hidden = (config.mask_value, config.mask_value)
    seen_0, seen_1, seen_2 = seen
    return np.array([*flat[:2], *flat[8:10], *(flat[2:4] if seen_0 else hidden),
                     *(flat[4:6] if seen_1 else hidden), *(flat[6:8] if seen_2 else hidden),
                     *obstacles], _FLOAT32)


PREDATOR_OBS_DIM = 14


def predator_observation_space(config: WorldConfig) -> spaces.Box:
    """One predator's 14 observation numbers (see `predator_observations`): nothing is masked,
    so positions lie in the arena and the velocity within `max_speed`."""
    high = np.full(PREDATOR_OBS_DIM, config.half_size, dtype=np.float32)
    high[2:4] = config.max_speed
    return spaces.Box(-high, high, dtype=np.float32)


def _predator_columns() -> np.ndarray:
    """(3, 14) where each predator's numbers lie in a world's [agent positions (8), agent
    velocities (8), obstacle positions (4)]: one gather builds every row."""
    columns = []
    for k in range(N_PREDATORS):
        own = 2 * (1 + k)
        others = [2 * (1 + j) + c for j in range(N_PREDATORS) if j != k for c in (0, 1)]
        columns.append([own, own + 1, 8 + own, 9 + own, 0, 1, *others, 16, 17, 18, 19])
    return np.array(columns)


_PREDATOR_COLUMNS = _predator_columns()
_PREDATOR_GATHER = operator.itemgetter(*_PREDATOR_COLUMNS.ravel().tolist())


def predator_observations_one(state: list[float], obstacles: list[float]) -> np.ndarray:
    """`predator_observations` of one world, with the same bits: (3, 14) float32 from its
    agents' positions and velocities (`PhysicsWorld.agent_state`) and its obstacles' positions,
    flattened, as Python floats (a NumPy gather on one row costs more than its 42 numbers)."""
    return np.array(_PREDATOR_GATHER(state + obstacles), dtype=np.float32).reshape(N_PREDATORS, -1)


def predator_observations(
    agent_positions: np.ndarray, agent_velocities: np.ndarray, obstacle_positions: np.ndarray
) -> np.ndarray:
    """(N, 3, 14) float32 observations of the predators, who see everything (no mask).

    Predator k's row: its own position (2) and velocity (2), the prey's position (2), the other
    two predators' positions in index order (4), the obstacles' positions (4). The opponent
    models' training signal (centralised training) and the predators' observations of
    `sim.multiagent`; the prey never sees them.
    """
    n = len(agent_positions)
    flat = np.concatenate([agent_positions.reshape(n, 2 * N_AGENTS),
                           agent_velocities.reshape(n, 2 * N_AGENTS),
                           obstacle_positions.reshape(n, 2 * N_OBSTACLES)], axis=1)
    return flat[:, _PREDATOR_COLUMNS].astype(np.float32)
