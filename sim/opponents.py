"""Predator policies: the paper's four scripted teams (section 4.1) and any registered plugin.

All three predators of a world share one policy, an `Opponent` registered by name with
`@register_opponent` (the paper's four below are registered the same way). A policy is

- vectorised over worlds: `act(view, noise, config)` maps a `PredatorView` of N worlds to
  (N, 3) integer actions in 0..4 (0 up, 1 right, 2 down, 3 left, 4 standby; `sim.actions`);
- given what the predators see: every body's position and the obstacles' (the predators see
  everything); the bodies' velocities and the predators' own observations on request;
- seeded by the world: its randomness is `noise`, (N, 3, NOISE_PER_PREDATOR) uniforms in [0, 1)
  for this step, drawn for the whole episode at reset from the world's own generator. It never
  draws random numbers itself, so the same noise gives the same actions;
- stateless: it keeps no memory from one step to the next, so it is reset with every episode
  and a world's snapshot (`sim.env.Snapshot`) holds everything a fork needs to step exactly as
  the original.

A policy may also state its move probabilities P(a | view) (`move_probabilities`), which the
ideal observer (`detection.ideal`) reads; `ScriptedTeam` gives them for the common kind that
picks one move and replaces it by a uniformly random one with a fixed probability.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Callable
from typing import ClassVar, TypeVar

import numpy as np

from sim import scenario
from sim.actions import DOWN, LEFT, N_ACTIONS, RIGHT, UP
from sim.config import WorldConfig

NOISE_PER_PREDATOR = 2  # uniforms per predator per step: [0] act randomly?, [1] which action

_Number = TypeVar("_Number", float, np.ndarray)  # one predator's number, or an array of them


class PredatorView:
    """What a predator policy reads at one step, for a batch of worlds (leading axes `...`).

    Args:
        positions: (..., 4, 2) the prey's position, then the three predators' (m).
        obstacles: (..., 2, 2) the two obstacles' positions (m).
        velocities: (..., 4, 2) the bodies' velocities (m/s), or a function that reads them
            (called only if a policy asks: reading the physics costs time), or None where they
            are unknown (the ideal observer reads positions off the prey's observations).
    """

    __slots__ = ("_velocities", "obstacles", "positions")

    def __init__(self, positions: np.ndarray, obstacles: np.ndarray,
                 velocities: np.ndarray | Callable[[], np.ndarray] | None = None) -> None:
        self.positions = positions
        self.obstacles = obstacles
        self._velocities = velocities

    @property
    def offsets(self) -> np.ndarray:
        """(..., 3, 2) the prey's position minus each predator's (m)."""
        return self.positions[..., :1, :] - self.positions[..., 1:, :]

    def velocities(self) -> np.ndarray:
        """(..., 4, 2) the bodies' velocities (m/s), prey first."""
        if self._velocities is None:
            raise ValueError("this view of the world holds no velocities (the ideal observer "
                             "reads positions only)")
        if callable(self._velocities):
            self._velocities = self._velocities()
        return self._velocities

    def observations(self) -> np.ndarray:
        """(N, 3, 14) float32 the predators' own observations (`scenario.predator_observations`,
        as `sim.multiagent` hands them to the predator agents)."""
        return scenario.predator_observations(self.positions, self.velocities(), self.obstacles)

    def __getitem__(self, rows: np.ndarray | slice) -> PredatorView:
        """The view of some worlds (rows of the first axis); velocities still read only if a
        policy asks."""
        velocities = self._velocities
        if callable(velocities):
            return PredatorView(self.positions[rows], self.obstacles[rows],
                                lambda: self.velocities()[rows])
        return PredatorView(self.positions[rows], self.obstacles[rows],
                            None if velocities is None else velocities[rows])


class Opponent:
    """A predator team's policy; subclass it, name it and register it (`register_opponent`)."""

    name: ClassVar[str] = ""
    """The policy's name: what commands, schedules and libraries call it."""

    def act(self, view: PredatorView, noise: np.ndarray, config: WorldConfig) -> np.ndarray:
        """(N, 3) integer actions of every predator of every world (see the module docstring).

        Args:
            view: what the predators see now, N worlds.
            noise: (N, 3, NOISE_PER_PREDATOR) this step's uniforms in [0, 1).
            config: the world's constants.
        """
        raise NotImplementedError

    def move_probabilities(self, view: PredatorView, config: WorldConfig) -> np.ndarray:
        """(..., 3, 5) P(a | view) of every predator's move, noise integrated out; only
        policies that know theirs define it (the ideal observer needs it)."""
        raise ValueError(f"opponent {self.name!r} does not state its move probabilities "
                         "(the ideal observer needs them)")


def _with_noise(actions: np.ndarray, noise: np.ndarray, p_random: float) -> np.ndarray:
    """Replace each action by a uniformly random one (standby included) with prob. p_random."""
    random_action = (noise[..., 1] * N_ACTIONS).astype(np.int64)
    return np.where(noise[..., 0] < p_random, random_action, actions)


class ScriptedTeam(Opponent):
    """A policy whose every predator picks one move from what it sees (`choose`) and replaces it
    by a uniformly random move, standby included, with probability eps (noise[..., 0] < eps,
    the move int(5 * noise[..., 1])), so that
        P(a | view) = (1 - eps) [a = choose(view)] + eps / 5.
    """

    def choose(self, view: PredatorView, config: WorldConfig) -> np.ndarray:
        """(..., 3) int64 the move each predator picks before the random replacement."""
        raise NotImplementedError

    def random_move_probability(self, config: WorldConfig) -> float:
        """eps: the probability that a predator replaces its move by a uniformly random one."""
        raise NotImplementedError

    def act(self, view: PredatorView, noise: np.ndarray, config: WorldConfig) -> np.ndarray:
        return _with_noise(self.choose(view, config), noise, self.random_move_probability(config))

    def move_probabilities(self, view: PredatorView, config: WorldConfig) -> np.ndarray:
        eps = self.random_move_probability(config)
        chosen = self.choose(view, config)
        p = np.full((*chosen.shape, N_ACTIONS), eps / N_ACTIONS)
        np.put_along_axis(p, chosen[..., None], 1.0 - eps + eps / N_ACTIONS, axis=-1)
        return p


OPPONENTS: dict[str, Opponent] = {}
"""Every registered predator policy by name, the paper's four first (tau_1..tau_4), then the
plugins' in the order they were loaded."""

OPPONENT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")
"""What a policy's name may be: it names a library's weights file."""


def register_opponent(cls: type[Opponent]) -> type[Opponent]:
    """Class decorator: make a predator policy known by its `name` to the world, the trainer,
    libraries and every command (`--opponent-plugin MODULE` loads the module that does this).

    Raises:
        ValueError: not an `Opponent` subclass, no name or one that is not a plain file name
            (it names the library's weights file), or a name already taken by another class.
    """
    if not (isinstance(cls, type) and issubclass(cls, Opponent)):
        raise ValueError(f"{cls!r} is not a subclass of sim.opponents.Opponent")
    name = getattr(cls, "name", "")
    if not isinstance(name, str) or not OPPONENT_NAME.fullmatch(name):
        raise ValueError(f"opponent class {cls.__qualname__} needs a name of letters, digits, "
                         f"'_' and '-' (got {name!r})")
    known = OPPONENTS.get(name)
    where = f"{cls.__module__}.{cls.__qualname__}"
    if known is not None and f"{type(known).__module__}.{type(known).__qualname__}" != where:
        raise ValueError(f"an opponent named {name!r} is already registered "
                         f"({type(known).__module__}.{type(known).__qualname__})")
    OPPONENTS[name] = cls()
    return cls


Team = Callable[..., np.ndarray]
"""A predator team: (N, 3, 14) float32 observations -> (N, 3) actions (see `register_team`)."""


def register_team(name: str, team: Team, *, uses_noise: bool = False) -> type[Opponent]:
    """Register a predator team of your own, e.g. one trained on the PettingZoo env of this world
    (`sim.multiagent`), as an opponent named `name`, to train responses against and detect.

    `team(observations)` maps the (N, 3, 14) float32 observations of the three predators of N
    worlds, exactly as the ParallelEnv hands them to `adversary_0..2`, to (N, 3) integer
    actions; with `uses_noise`, `team(observations, noise)` also gets this step's (N, 3,
    NOISE_PER_PREDATOR) uniforms (the world's seeded noise) for a stochastic policy. The team
    must be stateless (see the module docstring). Call it at a plugin module's import, so that
    `--opponent-plugin` registers it in every process.

    Returns:
        The registered `Opponent` subclass.
    """

    def act(self: Opponent, view: PredatorView, noise: np.ndarray,
            config: WorldConfig) -> np.ndarray:
        observations = view.observations()
        return team(observations, noise) if uses_noise else team(observations)

    where = getattr(team, "__module__", None) or "__main__"
    cls = type(f"Team[{name}]", (Opponent,), {"name": name, "act": act, "__module__": where,
                                             "__doc__": f"The predator team {team!r}."})
    return register_opponent(cls)


def opponent_names() -> tuple[str, ...]:
    """Every registered policy's name, in registration order."""
    return tuple(OPPONENTS)


def opponent(name: str) -> Opponent:
    """The registered policy `name`; a clear ValueError for an unknown name."""
    try:
        return OPPONENTS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown opponent policy {name!r}; known: {', '.join(OPPONENTS)} "
                         "(others come with --opponent-plugin MODULE)") from None


def opponent_index(name: str) -> int:
    """Index of a policy in `opponent_names()` (in this process: the worlds' own numbering);
    a clear ValueError for an unknown name."""
    opponent(name)
    return opponent_names().index(name)


def seed_key(name: str) -> int:
    """The number of policy `name` in seed trees (`numpy.random.SeedSequence` spawn keys): the
    paper's four keep their indices 0..3, any other name a number derived from the name alone,
    so seeds never depend on which plugins a process loaded, or in which order."""
    if name in OPPONENT_NAMES:
        return OPPONENT_NAMES.index(name)
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "big")


def predator_actions(
    opponent_ids: np.ndarray | int, view: PredatorView, noise: np.ndarray, config: WorldConfig
) -> np.ndarray:
    """Actions of every predator of every world, each world by its own policy.

    Args:
        opponent_ids: (N,) index into `opponent_names()` of each world's policy, or one int.
        view: what the predators of the N worlds see now.
        noise: (N, 3, NOISE_PER_PREDATOR) uniforms in [0, 1) for this step.
        config: the world's constants.

    Returns:
        (N, 3) int64 actions.

    Raises:
        ValueError: a policy returned actions of another shape, not integers, or out of 0..4.
    """
    policies = list(OPPONENTS.values())
    if isinstance(opponent_ids, int | np.integer):
        return _checked(policies[opponent_ids], view, noise, config)
    actions = np.empty(noise.shape[:2], dtype=np.int64)
    for k in np.unique(opponent_ids).tolist():
        rows = opponent_ids == k
        actions[rows] = _checked(policies[k], view[rows], noise[rows], config)
    return actions


def one_world_actions(opponent_id: int, view: PredatorView, noise: np.ndarray,
                      config: WorldConfig) -> list[int]:
    """`predator_actions` of one world (a view and noise of one row), as a list of 3 ints: the
    paper's four in Python floats (`act_one`, the same bits), any other policy as a batch."""
    policy = list(OPPONENTS.values())[opponent_id]
    # The paper's four only: a plugin's subclass of one may change what it reads.
    if isinstance(policy, _AxisPursuit) and type(policy).__module__ == __name__:
        return policy.act_one(view.positions.ravel().tolist(), noise.ravel().tolist(), config)
    return predator_actions(opponent_id, view, noise, config)[0].tolist()


def _checked(policy: Opponent, view: PredatorView, noise: np.ndarray,
             config: WorldConfig) -> np.ndarray:
    actions = policy.act(view, noise, config)
    if type(policy).__module__ == __name__:  # the paper's four: checked by their tests
        return actions
    actions = np.asarray(actions)
    shape = noise.shape[:2]
    if actions.shape != shape or actions.dtype.kind not in "iu" or (
            actions.size and not 0 <= int(actions.min()) <= int(actions.max()) < N_ACTIONS):
        raise ValueError(f"opponent {policy.name!r} returned actions of shape {actions.shape} "
                         f"and dtype {actions.dtype} (values {_span(actions)}); a policy "
                         f"returns {shape} integers in 0..{N_ACTIONS - 1}")
    return actions.astype(np.int64, copy=False)


def _span(actions: np.ndarray) -> str:
    if not actions.size or actions.dtype.kind not in "iufb":
        return "none"
    return f"{actions.min()}..{actions.max()}"


# The paper's four (section 4.1) ------------------------------------------------------------

_AXIS_MOVE_LIST = (DOWN, UP, LEFT, RIGHT)  # [2 * horizontal + towards positive]
_AXIS_MOVES = np.array(_AXIS_MOVE_LIST)


def _axis_action(dx: np.ndarray, dy: np.ndarray, horizontal: np.ndarray) -> np.ndarray:
    """Move along x (right/left by the sign of dx) where `horizontal`, else along y."""
    return _AXIS_MOVES[horizontal * 2 + (np.where(horizontal, dx, dy) > 0)]


def _axis_move(dx: float, dy: float, horizontal: bool) -> int:
    """`_axis_action` of one predator, in Python floats."""
    return _AXIS_MOVE_LIST[horizontal * 2 + ((dx if horizontal else dy) > 0)]


def moves_by_noise(probabilities: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """(..., 3) int64 each predator's move drawn from its (..., 3, 5) move probabilities by
    inverting their CDF at noise[..., 0], the world's uniform: a stochastic team's moves, with
    its probabilities stated exactly."""
    cdf = np.cumsum(probabilities, axis=-1)
    moves = (noise[..., :1] * cdf[..., -1:] >= cdf).sum(axis=-1)
    return np.minimum(moves, N_ACTIONS - 1).astype(np.int64)


def longer_axis_move(d: np.ndarray) -> np.ndarray:
    """(..., 2) displacements -> (...,) int64 the move along their longer axis, towards them
    (a helper for policies of your own)."""
    dx, dy = d[..., 0], d[..., 1]
    return _axis_action(dx, dy, np.abs(dx) > np.abs(dy))


class _AxisPursuit(ScriptedTeam):
    """The paper's four: each predator takes the move along one axis of its heading, towards
    it. `heading` reads floats and arrays alike, so that one world plays in Python floats
    (`act_one`; a NumPy batch of one row costs ~5x more) with the bits of a batch."""

    def heading(self, dx: _Number, dy: _Number,
                config: WorldConfig) -> tuple[_Number, _Number, _Number]:
        """The heading (hx, hy) of predators whose prey lies at offset (dx, dy), and whether
        they move along x."""
        raise NotImplementedError

    def choose(self, view: PredatorView, config: WorldConfig) -> np.ndarray:
        offsets = view.offsets
        return _axis_action(*self.heading(offsets[..., 0], offsets[..., 1], config))

    def act_one(self, positions: list[float], noise: list[float],
                config: WorldConfig) -> list[int]:
        """`act` of one world: its positions [x_prey, y_prey, x_0, y_0, ...] and the predators'
        noise [u_0, v_0, u_1, ...], flat lists; the noise replaces moves as `_with_noise`."""
        eps = self.random_move_probability(config)
        x, y = positions[0], positions[1]
        moves = []
        for k in (2, 4, 6):  # predator k // 2 - 1
            draw, random = noise[k - 2], noise[k - 1]
            if draw < eps:
                moves.append(int(random * N_ACTIONS))
            else:
                moves.append(_axis_move(*self.heading(x - positions[k], y - positions[k + 1],
                                                      config)))
        return moves


class _Greedy(_AxisPursuit):
    def random_move_probability(self, config: WorldConfig) -> float:
        return config.greedy_noise


@register_opponent
class Vertical(_Greedy):
    """tau_1, vertical-priority pursuit: close the vertical distance first, by moving up or down;
    once it is below `align_threshold`, move left or right towards the prey. Random moves with
    probability `greedy_noise`."""

    name = "vertical"

    def heading(self, dx: _Number, dy: _Number,
                config: WorldConfig) -> tuple[_Number, _Number, _Number]:
        return dx, dy, abs(dy) <= config.align_threshold


@register_opponent
class Horizontal(_Greedy):
    """tau_2, horizontal-priority pursuit: close the horizontal distance first, by moving left
    or right; once it is below `align_threshold`, move up or down towards the prey. Random moves
    with probability `greedy_noise`."""

    name = "horizontal"

    def heading(self, dx: _Number, dy: _Number,
                config: WorldConfig) -> tuple[_Number, _Number, _Number]:
        return dx, dy, abs(dx) > config.align_threshold


class Circling(_AxisPursuit):
    """Pursuit along the line to the prey turned by an angle (`radians`), each predator taking
    the move closest to that heading; the paper's circling teams turn it by
    `circling_angle_deg`, clockwise (`sign` +1) or counterclockwise (-1)."""

    sign: ClassVar[float]

    def random_move_probability(self, config: WorldConfig) -> float:
        return config.circling_noise

    def radians(self, config: WorldConfig) -> float:
        """The angle the line to the prey is turned by: `circling_angle_deg`, signed."""
        return self.sign * math.radians(config.circling_angle_deg)

    def heading(self, dx: _Number, dy: _Number,
                config: WorldConfig) -> tuple[_Number, _Number, _Number]:
        # The line to the prey turned by the circling angle; the closest of the moves.
        angle = self.radians(config)
        c, s = math.cos(angle), math.sin(angle)
        hx, hy = c * dx - s * dy, s * dx + c * dy
        return hx, hy, abs(hx) > abs(hy)


@register_opponent
class Clockwise(Circling):
    """tau_3, clockwise pursuit: spiral in on the prey while orbiting it clockwise, so that a
    predator's moves come in the sequence right, down, left, up. Takes a random action with
    probability `circling_noise`, so it is more random than tau_1 and tau_2."""

    name = "clockwise"
    sign = +1.0


@register_opponent
class Counterclockwise(Circling):
    """tau_4, counterclockwise pursuit: as tau_3, orbiting the other way, so that the moves come
    in the sequence left, down, right, up."""

    name = "counterclockwise"
    sign = -1.0


OPPONENT_NAMES: tuple[str, ...] = ("vertical", "horizontal", "clockwise", "counterclockwise")
"""The paper's opponent library T, in its order tau_1..tau_4: the default library's types."""
