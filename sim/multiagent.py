"""The PettingZoo adapter: the same predator-prey world with all four agents controlled.

The only module of `sim` that imports PettingZoo (an optional extra: `pip install
'bayes-lab[pettingzoo]'`), so `import sim` works without it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from sim import rendering, scenario
from sim.actions import N_ACTIONS, as_action
from sim.config import DEFAULT_CONFIG, WorldConfig
from sim.env import OneWorld, Snapshot, step_info
from sim.physics import N_PREDATORS
from sim.worlds import WorldBatch

PREDATORS = tuple(f"adversary_{k}" for k in range(N_PREDATORS))
PREY = "agent_0"
AGENTS = (*PREDATORS, PREY)
"""MPE's `simple_tag` names and order: the adversaries (predators 0-2), then the good agent."""

_UNUSED_OPPONENT = 0
"""What the world records as its opponent: nothing here reads it (the predators' actions are
given), but a reset still draws the episode's policy noise, so the generator moves exactly as
the Gymnasium env's."""


@dataclass(frozen=True)
class ParallelSnapshot(Snapshot):
    """A `sim.env.Snapshot` of a `PredatorPreyParallelEnv`: the same record (world, generator,
    step count), whose `fork()` builds a parallel env. Either env can `restore` either kind."""

    def fork(self) -> PredatorPreyParallelEnv:  # type: ignore[override]
        """A new parallel env in exactly this state."""
        env = PredatorPreyParallelEnv(config=self.config)
        env.restore(self)
        return env


class PredatorPreyParallelEnv(OneWorld, ParallelEnv):
    """The world of `sim.env.PredatorPreyEnv` as a PettingZoo `ParallelEnv`: a prey evades three
    predators among two obstacles in a walled 2-D arena (Pymunk physics), and every agent acts.

    Same bodies, physics, start and rewards as the Gymnasium env (see its docstring); there the
    predators follow a scripted opponent, here each is an agent. Given the actions that the
    Gymnasium env's opponent took, this env steps bit for bit as that env does.

    ## Agents
    MPE `simple_tag`'s names: `possible_agents == ["adversary_0", "adversary_1", "adversary_2",
    "agent_0"]`, the predators 0-2 and the prey. All four act every step; none leaves before the
    episode ends, and then all do (`agents` becomes empty).

    ## Action spaces
    `Discrete(5)` for every agent: 0 up, 1 right, 2 down, 3 left, 4 standby. A move sets the
    agent's velocity to `prey_speed` (prey) or `predator_speed` (predators) along that axis. The
    actions dict must hold exactly the live agents; a missing or unknown name, or an action that
    is not an integer in 0..4, raises a ValueError and leaves the env as it was.

    ## Observation spaces
    - `agent_0`: the Gymnasium env's `Box(14,)` float32: prey position and velocity, the three
      predators' positions (`mask_value` for a predator outside `vision_radius`), the two
      obstacles' positions.
    - `adversary_k`: `Box(14,)` float32, unmasked (`sim.scenario.predator_observations`): its own
      position (0-1) and velocity (2-3), the prey's position (4-5), the other two predators'
      positions in index order (6-9), the obstacles' positions (10-13).

    ## Rewards
    `agent_0`: the Gymnasium env's reward, per step from the predators in contact with the prey
    during the step: 0 predators +0.1, 1 predator -1, 2 predators -5, 3 predators -10.
    Every `adversary_k`: the negated prey reward (-0.1, +1, +5, +10), shared by the three. The
    game is zero-sum and the predators a team, as in MPE's `simple_tag` (whose adversaries all
    get +10 per contact of any of them); the paper's reward table, not MPE's +-10 per contact.

    ## Starting state
    As the Gymnasium env: obstacles, prey and predators at uniformly random, non-overlapping
    positions (rejection sampling from the generator that `reset(seed=...)` seeds), at rest. The
    reset then draws the episode's predator noise, which nothing here reads, so that one seed
    gives both envs the same layout and generator. `reset` reads no options.

    ## Episode end
    No termination; every agent is truncated after `episode_steps` (100) steps, where the
    Gymnasium env truncates. Stepping after that raises a RuntimeError: call `reset`.

    ## Infos
    Step: `agent_0` gets the Gymnasium env's info (`predator_actions`, `collisions`, `vision`),
    `adversary_k` gets `collision` (bool: it touched the prey during the step). Reset: `agent_0`
    gets `vision`, the adversaries empty dicts.

    ## State
    `state()`: as MPE, the four observations concatenated in `possible_agents` order, (56,)
    float32 in `state_space`.

    ## Arguments
    - `config`: a `sim.config.WorldConfig` with the world's constants.
    - `render_mode`: None, `rgb_array` or `rerun`, as the Gymnasium env's.

    ## Physics state
    As the Gymnasium env: `world` is the live `sim.physics.PhysicsWorld`; `snapshot()` returns
    an immutable `ParallelSnapshot` (a `sim.env.Snapshot`) whose `fork()` is a new parallel env
    that steps bit for bit as this one, mid-contact too; `restore(snapshot)` also takes a
    Gymnasium env's snapshot (and `PredatorPreyEnv.restore` this env's). `copy.deepcopy` and
    `pickle` go through a snapshot.
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "predator_prey_v1",
                                          "render_modes": list(rendering.RENDER_MODES),
                                          "render_fps": 1 / DEFAULT_CONFIG.dt,
                                          "is_parallelizable": True}
    _snapshot_type = ParallelSnapshot

    def __init__(self, *, config: WorldConfig = DEFAULT_CONFIG,
                 render_mode: str | None = None) -> None:
        self.config = config
        self._start_rendering(render_mode)
        self.metadata = {**self.metadata, "render_fps": 1 / config.dt}
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        # One object per agent: PettingZoo requires the same space on every call (seeding).
        predator_space = scenario.predator_observation_space(config)
        self.observation_spaces = {a: predator_space for a in PREDATORS}
        self.observation_spaces[PREY] = scenario.observation_space(config)
        self.action_spaces = {a: spaces.Discrete(N_ACTIONS) for a in AGENTS}
        lows = [self.observation_spaces[a].low for a in AGENTS]
        highs = [self.observation_spaces[a].high for a in AGENTS]
        self.state_space = spaces.Box(np.concatenate(lows), np.concatenate(highs),
                                      dtype=np.float32)
        self._batch = WorldBatch(config, 1)
        self._rng: np.random.Generator | None = None
        self._prey_obs = np.zeros(scenario.OBS_DIM, dtype=np.float32)
        self._predator_obs = np.zeros((N_PREDATORS, scenario.PREDATOR_OBS_DIM), dtype=np.float32)
        self._seen = np.zeros(N_PREDATORS, dtype=bool)

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[agent]

    @property
    def np_random(self) -> np.random.Generator:
        """The env's generator, seeded by `reset(seed=...)` (as `gymnasium.Env.np_random`)."""
        if self._rng is None:
            self._rng, _ = seeding.np_random()
        return self._rng

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        if seed is not None:
            self._rng, _ = seeding.np_random(seed)  # exactly as gymnasium.Env.reset
        self._batch.reset_world(0, self.np_random, _UNUSED_OPPONENT)
        self._episodes += 1
        self._observe()
        self.agents = list(AGENTS)
        infos: dict[str, dict[str, Any]] = {a: {} for a in PREDATORS}
        infos[PREY] = {"vision": self._seen}
        return self._observations(), infos

    def step(self, actions: dict[str, Any]) -> tuple[
        dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        if self._batch.worlds[0] is None:
            raise RuntimeError("call reset() before step()")
        if not self.agents:
            raise RuntimeError("the episode is over: call reset() before step()")
        if actions.keys() != set(self.agents):
            missing = sorted(set(self.agents) - actions.keys())
            unknown = sorted(map(str, actions.keys() - set(self.agents)))
            raise ValueError(f"expected one action per live agent; missing {missing}, "
                             f"unknown {unknown}")
        joint = [as_action(actions[a]) for a in AGENTS]  # predators, prey
        result = self._batch.step_one(joint[N_PREDATORS], joint[:N_PREDATORS])
        self._steps_taken += 1
        self._observe(result.obs, result.vision)

        reward = result.reward
        rewards = dict.fromkeys(PREDATORS, -reward)
        rewards[PREY] = reward
        terminations = dict.fromkeys(AGENTS, False)
        truncations = dict.fromkeys(AGENTS, bool(result.truncated))
        infos: dict[str, dict[str, Any]] = {
            a: {"collision": hit} for a, hit in zip(PREDATORS, result.collisions.tolist(),
                                                    strict=True)}
        infos[PREY] = step_info(result)
        observations = self._observations()
        if result.truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _observe(self, prey_obs: np.ndarray | None = None, seen: np.ndarray | None = None) -> None:
        """Cache every agent's observation of the world as it is now (`state` reads them)."""
        if prey_obs is None:
            obs, vision = self._batch.observe()
            prey_obs, seen = obs[0], vision[0]
        self._prey_obs, self._seen = prey_obs, seen
        self._predator_obs = self._batch.predator_observations_one()

    def _observations(self) -> dict[str, np.ndarray]:
        # Fresh arrays every call: a caller that edits one cannot change the next step's.
        observations = dict(zip(PREDATORS, self._predator_obs.copy(), strict=True))
        observations[PREY] = self._prey_obs.copy()
        return observations

    def state(self) -> np.ndarray:
        """(56,) float32: every agent's observation, in `possible_agents` order (as MPE)."""
        if self._batch.worlds[0] is None:
            raise RuntimeError("call reset() before state()")
        return np.concatenate([self._predator_obs.reshape(-1), self._prey_obs])

    def restore(self, snapshot: Snapshot) -> None:
        """Put this env in exactly the state of `snapshot` (either env's; same config)."""
        if snapshot.config != self.config:
            raise ValueError("the snapshot was taken in a world with other constants")
        self._batch.load(0, snapshot.world)
        self._rng = snapshot.generator()
        self._observe()
        self.agents = [] if snapshot.step >= self.config.episode_steps else list(AGENTS)

    def __getstate__(self) -> dict[str, Any]:
        # Pymunk spaces hold C pointers and callbacks: copy and pickle the snapshot instead.
        started = self._batch.worlds[0] is not None
        return {"config": self.config, "render_mode": self.render_mode,
                "snapshot": self.snapshot() if started else None, "rng": self._rng,
                "episodes": self._episodes, "steps_taken": self._steps_taken}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(config=state["config"], render_mode=state["render_mode"])
        if state["snapshot"] is not None:
            self.restore(state["snapshot"])
        self._rng = state["rng"]
        self._episodes, self._steps_taken = state["episodes"], state["steps_taken"]


def parallel_env(*, config: WorldConfig = DEFAULT_CONFIG,
                 render_mode: str | None = None) -> PredatorPreyParallelEnv:
    """A new `PredatorPreyParallelEnv` (MPE's `simple_tag_v3.parallel_env()` convention)."""
    return PredatorPreyParallelEnv(config=config, render_mode=render_mode)
