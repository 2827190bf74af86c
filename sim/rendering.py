"""Pictures of one world for the env's render modes: an RGB frame, or the bodies sent to rerun.

Both take the (6, 2) positions of `PhysicsWorld.positions` (prey, predators 0-2, obstacles 0-1)
and the prey's (3,) vision; neither changes the world or draws random numbers.
"""

from __future__ import annotations

import numpy as np

from sim.config import WorldConfig
from sim.physics import N_AGENTS, N_OBSTACLES, N_PREDATORS, radii

RENDER_MODES = ("rgb_array", "rerun")

FRAME_PIXELS = 256
"""Side of the square RGB frame (pixels), whatever the arena's size, so videos keep one shape."""
WALL_PIXELS = 8
"""Width of the wall drawn around the arena (pixels)."""

FLOOR_COLOR = (245, 245, 240)
WALL_COLOR = (60, 60, 60)
OBSTACLE_COLOR = (140, 140, 140)
PREY_COLOR = (40, 140, 255)
PREDATOR_COLOR = (230, 50, 40)
HIDDEN_PREDATOR_COLOR = (240, 170, 160)  # outside the prey's vision radius: paler
# The colours match viz.recording's, which sim cannot import (viz sits above sim).

AGENT_LABELS = ("prey", "predator 0", "predator 1", "predator 2")


class FramePainter:
    """Draws (FRAME_PIXELS, FRAME_PIXELS, 3) uint8 frames of one config's arena, y up.

    The arena's interior fills the frame inside a `WALL_PIXELS` border; pixel (row, col) shows
    the point at its centre, and a body covers the pixels whose centres lie within its radius.
    """

    def __init__(self, config: WorldConfig) -> None:
        h = config.half_size
        self.pixels_per_metre = (FRAME_PIXELS - 2 * WALL_PIXELS) / (2 * h)
        centres = np.arange(FRAME_PIXELS) + 0.5 - WALL_PIXELS
        self._x = centres / self.pixels_per_metre - h  # of each column (m)
        self._y = h - centres / self.pixels_per_metre  # of each row (m): row 0 at the top
        self._background = np.empty((FRAME_PIXELS, FRAME_PIXELS, 3), dtype=np.uint8)
        self._background[:] = WALL_COLOR
        inner = slice(WALL_PIXELS, FRAME_PIXELS - WALL_PIXELS)
        self._background[inner, inner] = FLOOR_COLOR
        self._radii = radii(config)

    def draw(self, positions: np.ndarray, vision: np.ndarray) -> np.ndarray:
        """A new frame of the bodies at `positions` (6, 2); predators not in `vision` paler."""
        frame = self._background.copy()
        colors = [PREY_COLOR] + [PREDATOR_COLOR if seen else HIDDEN_PREDATOR_COLOR
                                 for seen in vision] + [OBSTACLE_COLOR] * N_OBSTACLES
        for k in (4, 5, 1, 2, 3, 0):  # obstacles, predators, then the prey on top
            (x, y), r = positions[k], self._radii[k]
            dx2, dy2 = (self._x - x) ** 2, (self._y - y) ** 2
            frame[dy2[:, None] + dx2[None, :] <= r * r] = colors[k]
        return frame


def log_to_rerun(positions: np.ndarray, vision: np.ndarray, config: WorldConfig, *,
                 step: int, episode: int, entity: str = "env") -> None:
    """Log the bodies to the active rerun recording (none active: nothing happens).

    Entities: `entity/arena/walls` (static line strip of the walls' inner faces),
    `entity/arena/obstacles` and `entity/agents` (Points2D with true radii and labels), at time
    `step` on the `step` timeline and `episode` on the `episode` timeline.
    """
    import rerun as rr  # here, not at the top: importing rerun costs ~0.6 s that most runs skip

    h = config.half_size
    rr.log(f"{entity}/arena/walls", rr.LineStrips2D([[(-h, -h), (h, -h), (h, h), (-h, h),
                                                      (-h, -h)]], colors=[WALL_COLOR]),
           static=True)
    rr.set_time("step", sequence=step)
    rr.set_time("episode", sequence=episode)
    colors = [PREY_COLOR] + [PREDATOR_COLOR if seen else HIDDEN_PREDATOR_COLOR
                             for seen in np.asarray(vision).reshape(N_PREDATORS)]
    rr.log(f"{entity}/agents", rr.Points2D(positions[:N_AGENTS], radii=config.agent_radius,
                                           colors=colors, labels=list(AGENT_LABELS)))
    rr.log(f"{entity}/arena/obstacles", rr.Points2D(positions[N_AGENTS:],
                                                    radii=config.obstacle_radius,
                                                    colors=[OBSTACLE_COLOR]))
