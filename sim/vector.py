"""Many predator-prey worlds stepped together, as a Gymnasium vector env.

Each world has its own generator (seeded like a single env) and its own opponent; the predators'
policies, rewards and observations are computed for all worlds at once. World i of a vector
seeded with seeds[i] follows exactly the trajectory of a single `PredatorPreyEnv` reset with
seed=seeds[i] and given the same actions.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from sim import scenario
from sim.actions import N_ACTIONS, as_actions
from sim.config import DEFAULT_CONFIG, WorldConfig
from sim.opponents import opponent_index, opponent_names
from sim.physics import N_PREDATORS
from sim.worlds import WorldBatch


class VectorPredatorPrey(VectorEnv):
    """`num_envs` predator-prey worlds advanced in lock step.

    Episodes all last `episode_steps`, so every world truncates at the same step; autoreset is
    disabled: call `reset()` to start the next episodes.

    Args:
        num_envs: number of worlds.
        opponent: one policy name for every world, or one per world.
        config: the world's constants.
        max_episode_steps: a limit a caller gives `gym.make_vec` (the registration sets
            none); episodes always last `config.episode_steps`, so a smaller value is refused
            (shorten episodes through the config) and a larger one changes nothing.

    `gym.make_vec(sim.ENV_ID, num_envs=N, opponent=..., config=...)` returns this class (the
    registration's `vector_entry_point`).

    `copy.deepcopy` and `pickle` give an independent vector in exactly this state (as `fork`).

    `reset(seed=..., options={"opponent": ...})`: `seed` is an int (world i gets seed + i) or a
    list of one seed per world; `opponent` a name or a list of names. `step` returns infos with
    `predator_actions` (N, 3), `collisions` (N, 3) and `vision` (N, 3).
    """

    metadata: ClassVar[dict[str, Any]] = {"autoreset_mode": AutoresetMode.DISABLED}

    def __init__(
        self,
        num_envs: int,
        opponent: str | Sequence[str] = "vertical",
        config: WorldConfig = DEFAULT_CONFIG,
        max_episode_steps: int | None = None,
    ) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        if max_episode_steps is not None and max_episode_steps < config.episode_steps:
            raise ValueError(f"episodes last config.episode_steps = {config.episode_steps} steps; "
                             f"set WorldConfig.episode_steps instead of max_episode_steps = "
                             f"{max_episode_steps}")
        self.num_envs = num_envs
        self.config = config
        self.single_action_space = spaces.Discrete(N_ACTIONS)
        self.single_observation_space = scenario.observation_space(config)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._opponents = self._opponent_indices(opponent)
        self._rngs = [seeding.np_random()[0] for _ in range(num_envs)]
        self.batch = WorldBatch(config, num_envs)
        self._started = False

    def _opponent_indices(self, opponent: str | Sequence[str]) -> np.ndarray:
        names = [opponent] * self.num_envs if isinstance(opponent, str) else list(opponent)
        if len(names) != self.num_envs:
            raise ValueError(f"expected {self.num_envs} opponent names, got {len(names)}")
        return np.array([opponent_index(n) for n in names], dtype=np.int64)

    @property
    def opponents(self) -> list[str]:
        """Each world's opponent policy."""
        names = opponent_names()
        return [names[k] for k in self._opponents]

    def reset(
        self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            n = self.num_envs
            seeds = [seed + i for i in range(n)] if isinstance(seed, int) else list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"expected {self.num_envs} seeds, got {len(seeds)}")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        if options and "opponent" in options:
            self._opponents = self._opponent_indices(options["opponent"])
        for i, rng in enumerate(self._rngs):
            self.batch.reset_world(i, rng, int(self._opponents[i]))
        self._started = True
        obs, seen = self.batch.observe()
        return obs, {"vision": seen, "opponent": np.array(self.opponents)}

    def switch_opponents(self, opponent: str | Sequence[str]) -> None:
        """Change the predators' policy now, mid-episode: from the next step on they act by
        the new one (the noise drawn at reset stays: each policy reads it the same way)."""
        self._opponents = self._opponent_indices(opponent)
        self.batch.set_opponents(self._opponents)

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        return self._step(actions, None)

    def _step(
        self, actions: np.ndarray, predator_actions: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        result = self.batch.step(as_actions(actions, (self.num_envs,)), predator_actions)
        infos = {"predator_actions": result.predator_actions, "collisions": result.collisions,
                 "vision": result.vision}
        return (result.obs, result.rewards, np.zeros(self.num_envs, dtype=bool),
                np.full(self.num_envs, result.truncated), infos)

    def step_joint(
        self, actions: np.ndarray, predator_actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """`step`, with the (N, 3) predator actions given instead of taken from their policy:
        how the parallel planning world (env_p) replays reconstructed predator actions."""
        return self._step(actions, as_actions(predator_actions, (self.num_envs, N_PREDATORS)))

    def fork(self, worlds: Sequence[int] | None = None) -> VectorPredatorPrey:
        """A new vector in exactly the state of `worlds` (all by default): bodies, contacts,
        noise, step count and generator. As with `PredatorPreyEnv.snapshot`, the forks replay
        their worlds' Pymunk history (one step per step taken since the episode's reset), so
        they step bit-identically, and the worlds forked are left untouched."""
        if not self._started:
            raise RuntimeError("call reset() before fork()")
        rows = list(range(self.num_envs)) if worlds is None else [int(i) for i in worlds]
        names = self.opponents  # one list, not one per row
        other = VectorPredatorPrey(len(rows), [names[i] for i in rows], self.config)
        other.batch.load_all(0, [self.batch.state(i) for i in rows])
        for j, i in enumerate(rows):
            other._rngs[j].bit_generator.state = self._rngs[i].bit_generator.state
        other._started = True
        return other

    def append_forks(self, source: VectorPredatorPrey, worlds: Sequence[int]) -> None:
        """Add forks of `source`'s `worlds` (`fork`; `source` may be this vector) after this
        vector's worlds; both must be at the same step of their episodes."""
        if not (self._started and source._started):
            raise RuntimeError("call reset() before append_forks()")
        rows = [int(i) for i in worlds]
        states = [source.batch.state(i) for i in rows]
        self.batch.append(states)
        self._rngs = self._rngs + [seeding.np_random()[0] for _ in rows]
        for rng, i in zip(self._rngs[self.num_envs:], rows, strict=True):
            rng.bit_generator.state = source._rngs[i].bit_generator.state
        self._opponents = np.concatenate([self._opponents, source._opponents[rows]])
        self.num_envs += len(rows)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

    def __getstate__(self) -> dict[str, Any]:
        # As `fork`: each world's state with its Pymunk history, which `load` replays exactly.
        states = [self.batch.state(i) for i in range(self.num_envs)] if self._started else None
        return {"num_envs": self.num_envs, "opponents": self.opponents, "config": self.config,
                "spec": self.spec, "rngs": self._rngs, "states": states}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["num_envs"], state["opponents"], state["config"])
        self.spec = state["spec"]
        self._rngs = state["rngs"]
        if state["states"] is not None:
            for i, world in enumerate(state["states"]):
                self.batch.load(i, world)
            self._started = True

    def predator_observations(self) -> np.ndarray:
        """(N, 3, 14) float32: what each predator observes now (the opponent models' training
        signal; a detector must never use it online)."""
        return self.batch.predator_observations()
