"""Many predator-prey worlds advanced together: the core shared by the single env and `sim.vector`.

The physics of each world is its own Pymunk space (stepped one after another); the predators'
policies, rewards and observations are computed for all worlds at once with NumPy. A single env
is a batch of one, so a world's trajectory does not depend on how many worlds share its batch;
it steps with `step_one`, the same rules in Python floats with the same bits.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sim import scenario
from sim.actions import STANDBY
from sim.config import WorldConfig
from sim.opponents import (
    NOISE_PER_PREDATOR,
    PredatorView,
    one_world_actions,
    opponent_index,
    opponent_names,
    predator_actions,
)
from sim.physics import (
    N_AGENTS,
    N_PREDATORS,
    PhysicsWorld,
    SolverHistory,
    freeze_arrays,
    step_worlds,
)


@dataclass(frozen=True)
class WorldState:
    """The complete state of one world between two steps; arrays are read-only copies."""

    agent_positions: np.ndarray
    agent_velocities: np.ndarray
    obstacle_positions: np.ndarray
    touching: np.ndarray
    noise: np.ndarray
    """(episode_steps, 3, NOISE_PER_PREDATOR) the predators' uniforms for the whole episode."""
    opponent: str
    """The predators' policy (a name in `sim.opponents.OPPONENTS`)."""
    step: int
    history: SolverHistory | None = None
    """How the Pymunk space reached this state (its cached contacts and broad phase, which the
    arrays do not hold); None: a fresh space built from the arrays."""

    def __post_init__(self) -> None:
        freeze_arrays(self, ("agent_positions", "agent_velocities", "obstacle_positions",
                             "touching", "noise"))


@dataclass
class StepResult:
    """What one batched step returns; arrays have a leading world axis N."""

    obs: np.ndarray
    rewards: np.ndarray
    truncated: bool
    """All worlds of a batch share the step count, so they truncate together."""
    predator_actions: np.ndarray
    collisions: np.ndarray
    vision: np.ndarray


@dataclass(slots=True)
class OneStep:
    """What `WorldBatch.step_one` returns: the `StepResult` of one world, without the world
    axis."""

    obs: np.ndarray
    """(14,) float32."""
    reward: float
    truncated: bool
    predator_actions: np.ndarray
    """(3,) int64."""
    collisions: np.ndarray
    """(3,) bool."""
    vision: np.ndarray
    """(3,) bool."""


def _replays(state: WorldState) -> bool:
    """Whether `state`'s world is replayed from its history rather than built anew."""
    return state.history is not None and len(state.history.targets) > 0


class WorldBatch:
    """N worlds sharing one `WorldConfig`, each with its own layout, noise and opponent.

    Args:
        config: the world's constants.
        n: number of worlds.
    """

    def __init__(self, config: WorldConfig, n: int) -> None:
        self.config = config
        self.n = n
        self.worlds: list[PhysicsWorld | None] = [None] * n
        self.agent_positions = np.zeros((n, 4, 2))
        self.prey_velocity = np.zeros((n, 2))
        self.obstacle_positions = np.zeros((n, 2, 2))
        self.noise = np.zeros((n, config.episode_steps, N_PREDATORS, NOISE_PER_PREDATOR))
        self.opponent = np.zeros(n, dtype=np.int64)
        self._log: list[np.ndarray] = []
        """The target velocities of every step since the worlds were loaded (`attach`)."""
        self._handles = np.zeros(n, dtype=np.uint64)
        """Each world's `PhysicsWorld.handle` (0: none), kept as worlds are loaded."""
        self._shared_opponent: int | None = None
        self.t = 0
        """Steps taken in the current episode; all worlds of a batch share it."""

    def reset_world(self, i: int, rng: np.random.Generator, opponent: int) -> None:
        """Start a new episode in world i with draws from `rng`: the layout, then the noise;
        `opponent` indexes `sim.opponents.opponent_names()`."""
        agents, obstacles = scenario.sample_layout(rng, self.config)
        noise = rng.random(self.noise.shape[1:])
        self.load(i, WorldState(agents, np.zeros_like(agents), obstacles,
                                np.zeros(N_PREDATORS, dtype=bool), noise,
                                opponent_names()[opponent], 0))

    def load(self, i: int, state: WorldState) -> None:
        """Put world i in a state: a fresh Pymunk space built from its arrays or, when the state
        carries the space's history, that space replayed exactly (`PhysicsWorld.replay`)."""
        if _replays(state):
            self.load_all(i, [state])
        else:
            self._place(i, state, self._built(state))

    def load_all(self, first: int, states: Sequence[WorldState]) -> None:
        """`load` worlds first, first + 1, ... in `states`, their histories replayed together
        (`PhysicsWorld.replay_all`)."""
        replayed = [j for j, s in enumerate(states) if _replays(s)]
        worlds = dict(zip(replayed, PhysicsWorld.replay_all(
            self.config, [states[j].obstacle_positions for j in replayed],
            [states[j].history for j in replayed]), strict=True))
        for j, state in enumerate(states):
            self._place(first + j, state, worlds[j] if j in worlds else self._built(state))

    def _built(self, state: WorldState) -> PhysicsWorld:
        """A fresh world built from the arrays of `state`."""
        return PhysicsWorld(self.config, state.agent_positions, state.agent_velocities,
                            state.obstacle_positions, state.touching)

    def _place(self, i: int, state: WorldState, world: PhysicsWorld) -> None:
        """World i is `world`, in `state`."""
        self.worlds[i] = world
        self._handles[i] = world.handle or 0
        if state.step != self.t:  # the batch moves to another step (a new episode, a fork)
            self._log = []  # every world is loaded anew at that step, attached to this one
        world.attach(self._log, i)
        self.agent_positions[i] = state.agent_positions
        self.prey_velocity[i] = state.agent_velocities[0]
        self.obstacle_positions[i] = state.obstacle_positions
        self.noise[i] = state.noise
        self.opponent[i] = opponent_index(state.opponent)
        self._shared_opponent = None
        self.t = state.step

    def append(self, states: Sequence[WorldState]) -> None:
        """Add worlds in `states` (`load`ed) after the current ones; they must be at this
        batch's step."""
        if any(state.step != self.t for state in states):
            raise ValueError(f"worlds appended to a batch at step {self.t} must be at it too")
        m, n = len(states), self.n
        self.worlds.extend([None] * m)
        for name in ("agent_positions", "prey_velocity", "obstacle_positions", "noise",
                     "opponent", "_handles"):
            a = getattr(self, name)
            setattr(self, name, np.concatenate([a, np.zeros((m, *a.shape[1:]), a.dtype)]))
        self.n = n + m
        self.load_all(n, states)

    def set_opponents(self, opponents: np.ndarray) -> None:
        """(N,) each world's predator policy from the next step on."""
        self.opponent[:] = opponents
        self._shared_opponent = None

    def state(self, i: int) -> WorldState:
        """The complete state of world i, read exactly from its Pymunk space, with the space's
        history: a world loaded from it steps exactly as world i, which reading leaves as it was."""
        world = self.worlds[i]
        return WorldState(world.agent_positions(), world.agent_velocities(),
                          self.obstacle_positions[i], world.touching, self.noise[i],
                          opponent_names()[self.opponent[i]], self.t, world.history())

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, 14) prey observations and (N, 3) vision of the current positions."""
        seen = scenario.vision(self.agent_positions, self.config)
        obs = scenario.observe(self.agent_positions, self.prey_velocity, self.obstacle_positions,
                               seen, self.config)
        return obs, seen

    def predator_observations(self) -> np.ndarray:
        """(N, 3, 14) the predators' own observations now (see `scenario.predator_observations`)."""
        return scenario.predator_observations(self.agent_positions, self.velocities(),
                                              self.obstacle_positions)

    def predator_observations_one(self) -> np.ndarray:
        """(3, 14) `predator_observations` of a batch of one world, with the same bits."""
        (world,) = self.worlds
        return scenario.predator_observations_one(world.agent_state(),
                                                  self.obstacle_positions.ravel().tolist())

    def velocities(self) -> np.ndarray:
        """(N, 4, 2) every body's velocity now, read from the physics."""
        return np.array([w.agent_velocities() for w in self.worlds])

    def step(self, prey_actions: np.ndarray, actions: np.ndarray | None = None) -> StepResult:
        """Advance every world by one step with the prey's (N,) actions.

        `actions`, (N, 3), overrides the predators' policy (the parallel planning world of
        Bayes-Lab replays reconstructed predator actions); by default the opponent acts.
        """
        config = self.config
        if actions is None:
            t = min(self.t, config.episode_steps - 1)
            view = PredatorView(self.agent_positions, self.obstacle_positions, self.velocities)
            if self._shared_opponent is None:  # one policy for all worlds is the common case
                first = int(self.opponent[0])
                self._shared_opponent = first if (self.opponent == first).all() else -1
            opponent = self.opponent if self._shared_opponent < 0 else self._shared_opponent
            actions = predator_actions(opponent, view, self.noise[:, t], config)
        targets = scenario.target_velocities(prey_actions, actions, config)

        collisions, flat = step_worlds(self.worlds, targets, self._handles, self._log)
        self._moved(flat)

        obs, seen = self.observe()
        return StepResult(obs, scenario.rewards(collisions), self.t >= config.episode_steps,
                          actions, collisions, seen)

    def _moved(self, flat: np.ndarray) -> None:
        """Keep what a step left: (N, 10) rows of `PhysicsWorld.step` (positions, velocity)."""
        self.agent_positions = flat[:, :8].reshape(self.n, N_AGENTS, 2)
        self.prey_velocity = flat[:, 8:]
        self.t += 1

    def step_one(self, prey_action: int, actions: list[int] | None = None) -> OneStep:
        """`step` of a batch of one world, with the same bits: the rules in Python floats
        (`scenario.*_one`, `opponents.one_world_actions`), as a NumPy call on one row costs more
        than the number it computes."""
        config = self.config
        if actions is None:
            t = min(self.t, config.episode_steps - 1)
            view = PredatorView(self.agent_positions, self.obstacle_positions, self.velocities)
            actions = one_world_actions(int(self.opponent[0]), view, self.noise[:, t], config)
        targets = scenario.target_velocities_one(prey_action, actions, config)
        (world,) = self.worlds
        hits, flat = world.step(targets)
        self._moved(np.array(flat)[None])

        seen = scenario.vision_one(flat, config)
        obs = scenario.observe_one(flat, self.obstacle_positions.ravel().tolist(), seen, config)
        return OneStep(obs, scenario.reward_one(hits), self.t >= config.episode_steps,
                       np.array(actions, dtype=np.int64), np.array(hits, dtype=bool),
                       np.array(seen, dtype=bool))


def check_opponents(names: Sequence[str], config: WorldConfig, steps: int = 5) -> None:
    """Play each policy a few steps in two seeded worlds, so that an unknown name, or a plugin
    that returns actions of another shape or out of range, fails in one line before a command
    has computed or written anything (the world checks every step's actions too).

    Raises:
        ValueError: the first policy that cannot be played, and why.
    """
    twice = sorted({name for name in names if list(names).count(name) > 1})
    if twice:
        raise ValueError(f"opponent {twice[0]!r} is named twice")
    batch = WorldBatch(config, 2)
    rng = np.random.default_rng(0)
    standby = np.full(2, STANDBY)
    for name in names:
        k = opponent_index(name)
        for i in range(2):
            batch.reset_world(i, rng, k)
        for _ in range(min(steps, config.episode_steps)):
            batch.step(standby)
