"""The world's constants, with their units.

Lengths are in metres (m), times in seconds (s), speeds in m/s, masses in kg. The arena is the
square [-half_size, half_size]^2 with the origin at its centre and y pointing up.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class WorldConfig:
    """Physical and scenario constants of the predator-prey world."""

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

    def to_dict(self) -> dict[str, float | int]:
        """The constants as a JSON-ready dict (libraries store it to check compatibility)."""
        return asdict(self)


DEFAULT_CONFIG = WorldConfig()
