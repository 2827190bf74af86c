"""The Gymnasium adapter: one predator-prey world, the prey as the controlled agent."""

from __future__ import annotations

import pickle
from dataclasses import dataclass, field
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim import rendering, scenario
from sim.actions import N_ACTIONS, as_action
from sim.config import DEFAULT_CONFIG, WorldConfig
from sim.opponents import opponent_index, opponent_names
from sim.physics import PhysicsWorld
from sim.worlds import OneStep, WorldBatch, WorldState


def step_info(result: OneStep) -> dict[str, np.ndarray]:
    """The info dict of a world after a step."""
    return {
        "predator_actions": result.predator_actions,
        "collisions": result.collisions,
        "vision": result.vision,
    }


@dataclass(frozen=True)
class Snapshot:
    """An immutable record of one env's complete state: bodies, velocities, contact state, the
    episode's predator noise, the generator, the step count and the opponent.

    `fork()` builds a new, independent env in exactly this state; every fork of one snapshot, and
    the env it was taken from, step bit-identically under the same actions.
    """

    config: WorldConfig
    world: WorldState
    rng_state: bytes = field(repr=False)
    """The pickled state of the env's generator (bytes, so that it cannot be changed)."""

    @property
    def opponent(self) -> str:
        """Name of the predators' policy."""
        return self.world.opponent

    @property
    def step(self) -> int:
        """Steps taken in the episode so far."""
        return self.world.step

    def generator(self) -> np.random.Generator:
        """A new generator in the env's generator's state at the snapshot."""
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = pickle.loads(self.rng_state)
        return rng

    def fork(self) -> PredatorPreyEnv:
        """A new unwrapped env in exactly this state."""
        env = PredatorPreyEnv(config=self.config, opponent=self.opponent)
        env.restore(self)
        return env


class OneWorld:
    """What both env adapters over a one-world `WorldBatch` (`self._batch`) share: the live
    world, rendering and snapshots."""

    config: WorldConfig
    render_mode: str | None
    np_random: np.random.Generator
    _batch: WorldBatch
    _snapshot_type: ClassVar[type[Snapshot]]

    def _start_rendering(self, render_mode: str | None) -> None:
        if render_mode is not None and render_mode not in rendering.RENDER_MODES:
            known = ", ".join(rendering.RENDER_MODES)
            raise ValueError(f"unknown render_mode {render_mode!r}; known: {known}")
        self.render_mode = render_mode
        self._painter = (rendering.FramePainter(self.config) if render_mode == "rgb_array"
                         else None)
        self._episodes = 0  # resets and steps since this env was made: the rerun timelines
        self._steps_taken = 0

    def render(self) -> np.ndarray | None:
        """The current frame (`rgb_array`), or None after logging to rerun (`rerun`); see the
        class docstring. Without a render mode it warns and returns None, as Gymnasium's envs."""
        if self.render_mode is None:
            gym.logger.warn("render() was called without a render_mode; pass render_mode="
                            "'rgb_array' or 'rerun' when making the env")
            return None
        positions = self.world.positions()
        seen = scenario.vision(positions[None, :4], self.config)[0]
        if self._painter is not None:
            return self._painter.draw(positions, seen)
        rendering.log_to_rerun(positions, seen, self.config, step=self._steps_taken,
                               episode=self._episodes - 1)
        return None

    def snapshot(self) -> Snapshot:
        """An immutable snapshot of the complete state; see the class docstring."""
        if self._batch.worlds[0] is None:
            raise RuntimeError("call reset() before snapshot()")
        rng_state = pickle.dumps(self.np_random.bit_generator.state)
        return self._snapshot_type(self.config, self._batch.state(0), rng_state)

    @property
    def world(self) -> PhysicsWorld:
        """The live physics world (available after `reset`)."""
        world = self._batch.worlds[0]
        if world is None:
            raise RuntimeError("call reset() before using the world")
        return world

    @property
    def elapsed_steps(self) -> int:
        """Steps taken in the current episode."""
        return self._batch.t


class PredatorPreyEnv(OneWorld, gym.Env):
    """A prey evades three predators among two obstacles in a walled 2-D arena (Pymunk physics).

    The paper's predator-prey game (Wang et al., Appl. Sci. 2022, section 4.1). All bodies are
    circles; the prey and the predators are dynamic, the obstacles and the four walls static. An
    action sets a body's target velocity; Pymunk's solver handles every contact (frictionless,
    perfectly inelastic), so bodies push each other and stop at walls and obstacles. The three
    predators share one scripted policy from `sim.opponents` (the opponent).

    ## Action space
    `Discrete(5)`: 0 up, 1 right, 2 down, 3 left, 4 standby. A move sets the prey's velocity to
    `prey_speed` along that axis; standby sets it to zero. Anything else (5, -1, 1.5) raises a
    ValueError and leaves the env as it was.

    ## Observation space
    `Box(14,)` float32, in metres and m/s, arena centre at the origin, y up:

    | index | observation                  | range                                  |
    |-------|------------------------------|----------------------------------------|
    | 0-1   | prey position x, y           | [-half_size, half_size]                |
    | 2-3   | prey velocity x, y           | [-max_speed, max_speed]                |
    | 4-9   | predators 0-2 position x, y  | [-half_size, half_size] or mask_value  |
    | 10-13 | obstacles 0-1 position x, y  | [-half_size, half_size]                |

    The four rows are the named slices `sim.scenario.PREY_POSITION`, `PREY_VELOCITY`, `PREDATORS`
    and `OBSTACLES`; `predator_positions` and `obstacle_positions` there give (..., 3, 2) and
    (..., 2, 2) positions.

    A predator whose centre is farther than `vision_radius` from the prey's is masked: both of its
    coordinates are `mask_value` (-5 m by default, outside the arena). Obstacles are static and
    always given. Predators see everything (their view is not part of this env's observation).

    ## Rewards
    Per step, from a collision handler that records which predators touch the prey during the
    step: 0 predators +0.1, 1 predator -1, 2 predators -5, 3 predators -10.

    ## Starting state
    Obstacles, prey and predators at uniformly random, non-overlapping positions (rejection
    sampling from the env's generator; predators at least `spawn_prey_clearance` from the prey),
    all at rest. The whole episode's predator noise is drawn from the generator right after. A
    body that finds no place in `scenario.PLACEMENT_TRIES` draws (an arena too small for the
    radii and gaps) makes `reset` raise a one-line ValueError.

    ## Episode end
    No termination; truncation after `config.episode_steps` (100 by default) steps. The env
    truncates itself: its registration sets no `max_episode_steps`, so `gym.make(ENV_ID,
    config=...)` wraps it in no TimeLimit and `env.spec.max_episode_steps` is None; read the
    episode length from `env.unwrapped.config.episode_steps`.

    ## Info
    Every step: `predator_actions` (3,) int, `collisions` (3,) bool (predators in contact with
    the prey during the step), `vision` (3,) bool (predators the prey sees after the step). Reset:
    `vision` and `opponent` (the policy's name).

    ## Arguments
    - `opponent`: the predators' policy: `vertical`, `horizontal`, `clockwise` or
      `counterclockwise` (tau_1..tau_4), or any policy registered with
      `sim.opponents.register_opponent`; `reset(options={"opponent": name})` changes it for the
      next episode.
    - `config`: a `sim.config.WorldConfig` with the world's constants (documented with units).
    - `render_mode`: None, `rgb_array` or `rerun` (see Rendering).

    ## Rendering
    `metadata["render_fps"]` is 1 / dt (10 by default). With `render_mode="rgb_array"`,
    `render()` returns a (256, 256, 3) uint8 frame of the arena, y up, whatever its size: walls
    dark grey, obstacles grey, the prey blue, the predators red (pale red when the prey cannot
    see them); `gymnasium.wrappers.RecordVideo` records it. With `render_mode="rerun"`,
    `render()` logs the bodies to the active rerun recording (`rr.init(..., spawn=True)` for a
    live viewer, `rr.save(path)` for a file): `env/agents` and `env/arena/obstacles` as Points2D
    with true radii, on the timelines `step` (steps taken by this env since it was made) and
    `episode` (its resets), and the walls as a static `env/arena/walls`. See `sim.rendering`.

    ## Physics state
    `env.unwrapped.world` is the live `sim.physics.PhysicsWorld` (`positions()`, `velocities()`,
    `radii()`). `snapshot()` returns an immutable `Snapshot`; `snapshot.fork()` a new env in
    exactly that state. Pymunk's solver caches contacts from step to step, which no array of
    positions holds, so a snapshot also holds the space's history since the episode's reset (the
    commanded velocities) and a fork replays it: every fork agrees bit for bit with this env,
    mid-contact too, and taking a snapshot leaves this env's own future exactly as it was. A
    fork taken t steps into an episode costs t steps of physics.

    `copy.deepcopy(env)` and `pickle.loads(pickle.dumps(env))` go through a snapshot too: the
    copy is an independent env in exactly this state (generator, opponent, render mode and
    spec included) that steps bit-identically under the same actions.

    ## Version history
    - v1: predators at 0.55 m/s (was 0.7), greedy noise 0.05 (was 0.1), circling noise 0.15 at
      35 degrees (was 0.3 at 50): with v0's constants the circling predators were so weak that
      one evasive policy answered all of them, and no policy library was worth reusing.
    - v0: first release.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(rendering.RENDER_MODES),
                                          "render_fps": 1 / DEFAULT_CONFIG.dt}
    _snapshot_type = Snapshot

    def __init__(self, opponent: str = "vertical", config: WorldConfig = DEFAULT_CONFIG,
                 render_mode: str | None = None) -> None:
        self.config = config
        self._start_rendering(render_mode)
        self._opponent = opponent_index(opponent)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = scenario.observation_space(config)
        self._batch = WorldBatch(config, 1)
        # Per instance: the frame rate follows this config's dt, and wrappers that append
        # render modes (RenderCollection) must not change the class's list.
        self.metadata = {"render_modes": list(rendering.RENDER_MODES), "render_fps": 1 / config.dt}

    @property
    def opponent(self) -> str:
        """Name of the predators' policy in the current (or next) episode."""
        return opponent_names()[self._opponent]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options and "opponent" in options:
            self._opponent = opponent_index(options["opponent"])
        self._batch.reset_world(0, self.np_random, self._opponent)
        self._episodes += 1
        obs, seen = self._batch.observe()
        return obs[0], {"vision": seen[0], "opponent": self.opponent}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._batch.worlds[0] is None:
            raise RuntimeError("call reset() before step()")
        result = self._batch.step_one(as_action(action))
        self._steps_taken += 1
        return result.obs, result.reward, False, result.truncated, step_info(result)

    def predator_observations(self) -> np.ndarray:
        """(3, 14) float32: what each predator observes now (see `sim.scenario`)."""
        return self._batch.predator_observations()[0]

    def __getstate__(self) -> dict[str, Any]:
        # Pymunk spaces hold C pointers and callbacks: copy and pickle the snapshot instead.
        started = self._batch.worlds[0] is not None
        return {"opponent": self.opponent, "config": self.config, "render_mode": self.render_mode,
                "spec": self.spec, "snapshot": self.snapshot() if started else None,
                "np_random": self._np_random, "np_random_seed": self._np_random_seed,
                "episodes": self._episodes, "steps_taken": self._steps_taken}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["opponent"], state["config"], state["render_mode"])
        if state["snapshot"] is not None:
            self.restore(state["snapshot"])
        self._opponent = opponent_index(state["opponent"])
        self.spec = state["spec"]
        self._np_random, self._np_random_seed = state["np_random"], state["np_random_seed"]
        self._episodes, self._steps_taken = state["episodes"], state["steps_taken"]

    def restore(self, snapshot: Snapshot) -> None:
        """Put this env in exactly the state of `snapshot` (same config required)."""
        if snapshot.config != self.config:
            raise ValueError("the snapshot was taken in a world with other constants")
        self._batch.load(0, snapshot.world)
        self._opponent = opponent_index(snapshot.world.opponent)
        self.np_random = snapshot.generator()
