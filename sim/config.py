"""The world's constants, with their units.

Lengths are in metres (m), times in seconds (s), speeds in m/s, masses in kg. The arena is the
square [-half_size, half_size]^2 with the origin at its centre and y pointing up.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields


@dataclass(frozen=True)
class WorldConfig:
    """Physical and scenario constants of the predator-prey world.

    Construction refuses a value that is not physical (a zero or negative length, speed, mass,
    time or count, a probability outside [0, 1], NaN or infinity, a mask inside the arena, a body
    that does not fit in it) with a one-line ValueError naming the field.
    """

    half_size: float = 4.0
    """Half the side of the square arena (m): the walls' inner faces lie at +-half_size."""
    agent_radius: float = 0.3
    """Radius of the prey and of each predator (m)."""
    obstacle_radius: float = 0.5
    """Radius of each of the two static circular obstacles (m)."""
    agent_mass: float = 1.0
    """Mass of the prey and of each predator (kg); equal masses share contact impulses evenly."""
    prey_speed: float = 1.2
    """Target speed of the prey when it moves (m/s)."""
    predator_speed: float = 0.55
    """Target speed of a predator when it moves (m/s)."""
    max_speed: float = 1.6
    """Largest speed reported for a body after a step (m/s): contacts can push a body past its
    own command, which the next step replaces anyway; a speed above this is scaled back to it."""
    dt: float = 0.1
    """Duration of one environment step (s)."""
    substeps: int = 8
    """Physics substeps per environment step; contact detection is discrete, so this bounds the
    first-contact overlap to about (closing speed * dt / substeps)."""
    solver_iterations: int = 5
    """Iterations of Pymunk's contact solver per substep."""
    collision_slop: float = 0.002
    """Overlap (m) Pymunk tolerates before it pushes bodies apart."""
    vision_radius: float = 2.5
    """The prey sees a predator whose centre lies within this distance of its own centre (m)."""
    mask_value: float = -5.0
    """Both coordinates of a predator the prey cannot see are replaced by this value (m); it lies
    outside the arena, so it can never be confused with a real position."""
    spawn_gap: float = 0.1
    """Smallest gap (m) between any two bodies, and between a body and a wall, at reset."""
    spawn_prey_clearance: float = 1.0
    """Smallest gap (m) between the prey and any predator at reset, so no episode starts caught."""
    episode_steps: int = 100
    """Steps per episode; the episode is truncated after this many."""
    align_threshold: float = 0.3
    """`vertical` / `horizontal`: the priority axis counts as closed below this distance (m)."""
    greedy_noise: float = 0.05
    """`vertical` / `horizontal`: probability of a uniformly random action instead."""
    circling_noise: float = 0.15
    """`clockwise` / `counterclockwise`: probability of a uniformly random action instead."""
    circling_angle_deg: float = 35.0
    """`clockwise` / `counterclockwise`: angle (degrees) between the heading and the line to the
    prey; 0 is straight pursuit, 90 a pure orbit."""

    def __post_init__(self) -> None:
        for f in fields(self):
            _check_field(f.name, getattr(self, f.name))
        if abs(self.mask_value) <= self.half_size:  # a masked predator would look like a real one
            raise ValueError(f"WorldConfig.mask_value must lie outside the arena (|mask_value| > "
                             f"half_size = {self.half_size}), got {self.mask_value}")
        fastest = max(self.prey_speed, self.predator_speed)
        if self.max_speed < fastest:  # the cap would misreport every unobstructed move
            raise ValueError(f"WorldConfig.max_speed must be at least the agents' speeds "
                             f"({fastest}), got {self.max_speed}")
        for name in ("agent_radius", "obstacle_radius"):
            if getattr(self, name) + self.spawn_gap >= self.half_size:
                raise ValueError(f"WorldConfig.{name} plus spawn_gap must be below half_size "
                                 f"({self.half_size}), got {getattr(self, name)}")

    def to_dict(self) -> dict[str, float | int]:
        """The constants as a JSON-ready dict (libraries store it to check compatibility)."""
        return asdict(self)


_POSITIVE = frozenset({"half_size", "agent_radius", "obstacle_radius", "agent_mass", "prey_speed",
                       "predator_speed", "max_speed", "dt", "vision_radius"})
_NON_NEGATIVE = frozenset({"collision_slop", "spawn_gap", "spawn_prey_clearance",
                           "align_threshold"})
_COUNTS = frozenset({"substeps", "solver_iterations", "episode_steps"})
_PROBABILITIES = frozenset({"greedy_noise", "circling_noise"})


def _check_field(name: str, value: object) -> None:
    """A one-line ValueError unless `value` is a physical value of field `name` (NaN never is)."""
    if name in _COUNTS:
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"WorldConfig.{name} must be a positive integer, got {value!r}")
        return
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"WorldConfig.{name} must be a finite number, got {value!r}")
    if name in _POSITIVE and not value > 0:
        raise ValueError(f"WorldConfig.{name} must be positive, got {value!r}")
    if name in _NON_NEGATIVE and not value >= 0:
        raise ValueError(f"WorldConfig.{name} must not be negative, got {value!r}")
    if name in _PROBABILITIES and not 0 <= value <= 1:
        raise ValueError(f"WorldConfig.{name} is a probability in [0, 1], got {value!r}")
    if name == "circling_angle_deg" and not 0 <= value <= 90:  # 0 pursuit .. 90 pure orbit
        raise ValueError(f"WorldConfig.{name} must lie in [0, 90], got {value!r}")


DEFAULT_CONFIG = WorldConfig()
