"""The physical layer: one Pymunk space with the six round bodies and the four walls.

Nothing here knows about rewards, observations or policies (those are `sim.scenario` and
`sim.opponents`); it only moves bodies to their target velocities and reports contacts.
"""

from __future__ import annotations

import functools
import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pymunk
from pymunk._chipmunk_cffi import ffi, lib

from sim.config import WorldConfig

_BOUND = ("cpSpaceNew", "cpBodyNew", "cpCircleShapeNew", "cpSpaceSetIterations",
          "cpSpaceSetCollisionSlop", "cpBodySetPosition", "cpSpaceAddBody", "cpSpaceAddShape",
          "cpBodySetVelocity", "cpSpaceStep", "cpBodyGetPosition", "cpBodyGetVelocity",
          "cpSpaceRemoveShape", "cpSpaceRemoveBody", "cpSpaceFree", "cpShapeFree", "cpBodyFree",
          "cpBodyNewStatic", "cpSegmentShapeNew", "cpShapeSetFriction", "cpShapeSetElasticity",
          "cpShapeSetCollisionType", "cpSpaceSetGravity", "cpSpaceAddCollisionHandler")
"""The Chipmunk functions the C loops call, in the order `_chipmunk_loops.bind` takes them."""


def _address(pointer: object) -> int:
    return int(ffi.cast("uintptr_t", pointer))


try:  # the C loops (`sim/_chipmunk_loops.c`), built by `pip install` where a compiler is
    from sim import _chipmunk_loops
except ImportError:  # none: the Python loops, with the same calls and the same bits
    _chipmunk_loops = None
else:
    _chipmunk_loops.bind(tuple(_address(ffi.addressof(lib, name)) for name in _BOUND))

N_AGENTS = 4  # the prey, then predators 0-2
N_PREDATORS = 3
N_OBSTACLES = 2
N_BODIES = N_AGENTS + N_OBSTACLES

_PREY_TYPE = 1
_PREDATOR_TYPES = (2, 3, 4)  # one per predator, so a handler knows its predator without lookups


@dataclass(frozen=True)
class SolverHistory:
    """How to rebuild a stepped world exactly: the arrays it was built from and the commanded
    target velocities of every step since (`PhysicsWorld.history`)."""

    agent_positions: np.ndarray
    """(4, 2) positions the world was built with (m)."""
    agent_velocities: np.ndarray
    """(4, 2) velocities it was built with (m/s)."""
    touching: np.ndarray
    """(3,) its contact state when built."""
    targets: np.ndarray
    """(steps, 4, 2) the target velocities of every step since (m/s)."""

    def __post_init__(self) -> None:
        freeze_arrays(self, ("agent_positions", "agent_velocities", "touching", "targets"))


def freeze_arrays(record: object, names: tuple[str, ...]) -> None:
    """Replace the fields `names` of a frozen dataclass by read-only copies of themselves."""
    for name in names:
        array = np.array(getattr(record, name))
        array.setflags(write=False)
        object.__setattr__(record, name, array)


class PhysicsWorld:
    """A Pymunk space holding the prey, three predators, two static obstacles and four walls.

    Rows of every array are ordered prey, predators 0-2, obstacles 0-1. Agents are frictionless,
    perfectly inelastic, non-rotating circles of equal mass; each step sets their velocities to the
    commanded targets and lets the contact solver resolve every overlap over `config.substeps`
    substeps. A collision handler records which predators touch the prey during the step.

    A world is always built from plain arrays (never copied from another space), so two worlds
    built from the same arrays hold identical Pymunk state and step bit-identically. Stepping
    also changes state that the arrays do not hold (the solver's cached contacts and its
    broad-phase tree), so a world remembers what it was built from and every command since
    (`history`): `replay` of that history rebuilds it exactly, without touching this one.

    Args:
        config: the world's constants.
        agent_positions: (4, 2) positions of the prey and predators (m).
        agent_velocities: (4, 2) velocities (m/s).
        obstacle_positions: (2, 2) centres of the obstacles (m).
        touching: (3,) which predators are in contact with the prey (the contact state that the
            collision handler carries from one step to the next).
        in_pymunk: build it through Pymunk's own objects even where `sim._chipmunk_loops` is
            built (a reference; it steps with the same bits, world by world).
    """

    def __init__(
        self,
        config: WorldConfig,
        agent_positions: np.ndarray,
        agent_velocities: np.ndarray,
        obstacle_positions: np.ndarray,
        touching: np.ndarray,
        *,
        in_pymunk: bool = False,
    ) -> None:
        self.config = config
        self._substep_dt = config.dt / config.substeps
        self._built_from = (np.array(agent_positions, dtype=np.float64),
                            np.array(agent_velocities, dtype=np.float64),
                            np.array(touching, dtype=bool))
        self._commands: list[list[list[float]]] = []
        self._logged: tuple[list[np.ndarray], int, int] | None = None
        """(a batch's log, this world's row in it, the first step that is this world's): the
        commands of the steps `step_worlds` took since, kept there (`attach`)."""
        self._obstacles = np.array(obstacle_positions, dtype=np.float64).reshape(N_OBSTACLES, 2)
        touching = [bool(x) for x in np.asarray(touching).reshape(N_PREDATORS)]
        if in_pymunk or _chipmunk_loops is None:
            self._build_in_pymunk(touching)
        else:
            self._build_in_c(touching)

    def _build_in_pymunk(self, touching: list[bool]) -> None:
        config, (positions, velocities, _) = self.config, self._built_from
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.iterations = config.solver_iterations
        space.collision_slop = config.collision_slop
        self.space = space
        self.handle = None
        """The world's handle in `sim._chipmunk_loops` (None: built in Pymunk)."""
        self._bodies: list[pymunk.Body] = []
        for i in range(N_AGENTS):
            body = pymunk.Body(config.agent_mass, math.inf)
            body.position = (float(positions[i, 0]), float(positions[i, 1]))
            body.velocity = (float(velocities[i, 0]), float(velocities[i, 1]))
            shape = pymunk.Circle(body, config.agent_radius)
            shape.friction = 0.0
            shape.elasticity = 0.0
            shape.collision_type = _PREY_TYPE if i == 0 else _PREDATOR_TYPES[i - 1]
            space.add(body, shape)
            self._bodies.append(body)

        for x, y in self._obstacles:
            shape = pymunk.Circle(space.static_body, config.obstacle_radius, (float(x), float(y)))
            shape.friction = 0.0
            shape.elasticity = 0.0
            space.add(shape)

        for a, b in _wall_ends(config):
            wall = pymunk.Segment(space.static_body, a, b, WALL_RADIUS)
            wall.friction = 0.0
            wall.elasticity = 0.0
            space.add(wall)

        self._touching = touching
        self._hits = list(touching)
        for k, predator_type in enumerate(_PREDATOR_TYPES):
            space.on_collision(_PREY_TYPE, predator_type, begin=self._begin,
                               separate=self._separate, data=k)
        # Hot path: Chipmunk's C calls directly. Pymunk's Python wrappers (`Space.step`, the
        # `Body.velocity` property) cost ~5x the physics here; nothing is added or removed during
        # a step, which is all that `Space.step`'s extra bookkeeping handles.
        self._c_space = space._space
        self._c_bodies = [body._body for body in self._bodies]

    def _build_in_c(self, touching: list[bool]) -> None:
        """The Chipmunk calls of `_build_in_pymunk`, in its order, in `sim._chipmunk_loops`
        (a tenth of the cost), the contact flags kept there by C collision handlers."""
        config, (positions, velocities, _) = self.config, self._built_from
        (x0, y0), (x1, y1) = self._obstacles.tolist()
        statics = np.array([x0, y0, config.obstacle_radius, x1, y1, config.obstacle_radius,
                            *_walls_flat(config)])
        self.handle = _chipmunk_loops.build_world(
            positions.ctypes.data, velocities.ctypes.data, statics.ctypes.data,
            sum(1 << k for k, t in enumerate(touching) if t), config.agent_mass,
            config.agent_radius, config.solver_iterations, config.collision_slop)
        weakref.finalize(self, _chipmunk_loops.free_world, self.handle)
        space, *bodies = _chipmunk_loops.pointers(self.handle)
        self._c_space = ffi.cast("cpSpace *", space)
        self._c_bodies = [ffi.cast("cpBody *", body) for body in bodies]

    @property
    def touching(self) -> list[bool]:
        """Which of the 3 predators touch the prey now."""
        if self.handle is None:
            return list(self._touching)
        return _chipmunk_loops.touching(self.handle)

    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, k: int) -> None:
        self._touching[k] = True
        self._hits[k] = True

    def _separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, k: int) -> None:
        self._touching[k] = False

    def step(self, targets: list[list[float]]) -> tuple[list[bool], list[float]]:
        """Advance one environment step.

        Args:
            targets: 4 target velocities [vx, vy] of the prey and predators (m/s).

        Returns:
            Which of the 3 predators were in contact with the prey at any substep, and the
            agents' new positions flattened as [x_prey, y_prey, x_0, y_0, ...] (m) followed by
            the prey's new velocity (m/s, capped at `max_speed`): 10 numbers.
        """
        self._take_logged()
        self._commands.append(targets)
        set_velocity = lib.cpBodySetVelocity
        for body, target in zip(self._c_bodies, targets, strict=True):
            set_velocity(body, target)
        flat = self._advance()
        return self._step_hits(), flat + list(self._capped_velocity(self._c_bodies[0]))

    def _step_hits(self) -> list[bool]:
        """The contacts of the step just taken; the next step's start from the contacts now
        (the handlers add every contact that begins)."""
        if self.handle is not None:
            return _chipmunk_loops.take_hits(self.handle)
        hits = list(self._hits)
        self._hits[:] = self._touching
        return hits

    def _advance(self) -> list[float]:
        """The substeps of one step; the agents' new positions, flattened (m)."""
        space, h = self._c_space, self._substep_dt
        for _ in range(self.config.substeps):
            lib.cpSpaceStep(space, h)
        return self._flat_positions()

    def _flat_positions(self) -> list[float]:
        """[x_prey, y_prey, x_0, y_0, ...] (m), read from Chipmunk."""
        flat: list[float] = []
        for body in self._c_bodies:
            p = lib.cpBodyGetPosition(body)
            flat += (p.x, p.y)
        return flat

    def attach(self, log: list[np.ndarray], row: int) -> None:
        """The commands of this world's next `step_worlds` steps are row `row` of the (N, 4, 2)
        arrays that they append to `log` (a batch's, shared by its worlds)."""
        self._take_logged()
        self._logged = (log, row, len(log))

    def _take_logged(self) -> None:
        """Move the commands kept in the log into `_commands`; stay attached from here on."""
        if self._logged is not None:
            log, row, first = self._logged
            self._commands.extend(step[row] for step in log[first:])
            self._logged = (log, row, len(log))

    def history(self) -> SolverHistory:
        """What this world was built from and every command since: enough to rebuild it exactly
        (`replay`), cached contacts included."""
        self._take_logged()
        positions, velocities, touching = self._built_from
        return SolverHistory(positions, velocities, touching,
                             np.array(self._commands, dtype=np.float64).reshape(-1, N_AGENTS, 2))

    @classmethod
    def replay(cls, config: WorldConfig, obstacle_positions: np.ndarray,
               history: SolverHistory) -> PhysicsWorld:
        """A new world in exactly the Pymunk state of the world whose `history` this is: built
        from the same arrays and given the same commands, it made the same calls to Chipmunk.
        Costs one step per command."""
        return cls.replay_all(config, [obstacle_positions], [history])[0]

    @classmethod
    def replay_all(cls, config: WorldConfig, obstacle_positions: Sequence[np.ndarray],
                   histories: Sequence[SolverHistory]) -> list[PhysicsWorld]:
        """`replay` of many worlds, with the same bits: where they were built in
        `sim._chipmunk_loops` and have as many commands, each command of them all in one C
        loop (`step_worlds`'s)."""
        worlds = [cls(config, h.agent_positions, h.agent_velocities, o, h.touching)
                  for o, h in zip(obstacle_positions, histories, strict=True)]
        handles = np.array([w.handle or 0 for w in worlds], dtype=np.uint64)
        if (_chipmunk_loops is None or not worlds or not handles.all()
                or len({len(h.targets) for h in histories}) > 1):
            for world, history in zip(worlds, histories, strict=True):
                for targets in history.targets.tolist():
                    world.step(targets)
            return worlds
        out = np.empty((len(worlds), 2 * N_AGENTS + 2))
        hits = np.empty((len(worlds), N_PREDATORS), dtype=bool)
        commands = np.stack([h.targets for h in histories], axis=1)  # (S, N, 4, 2)
        for targets in commands:
            targets = np.ascontiguousarray(targets, dtype=np.float64)
            _chipmunk_loops.step_worlds(len(worlds), handles.ctypes.data, targets.ctypes.data,
                                        config.substeps, worlds[0]._substep_dt,
                                        out.ctypes.data, hits.ctypes.data)
        for world, history in zip(worlds, histories, strict=True):
            world._commands = list(history.targets)
        return worlds

    def _capped_velocity(self, body: object) -> tuple[float, float]:
        # Every step commands each agent's velocity afresh, so the velocity a step leaves behind
        # only matters as what is reported: contacts (and Pymunk's warm-started impulses) can
        # push a body past its own command, and a reported speed above max_speed is scaled back.
        v = lib.cpBodyGetVelocity(body)
        speed2, cap2 = v.x * v.x + v.y * v.y, self.config.max_speed**2
        if speed2 <= cap2:
            return v.x, v.y
        scale = math.sqrt(cap2 / speed2)
        return v.x * scale, v.y * scale

    def agent_positions(self) -> np.ndarray:
        """(4, 2) float64 positions of the prey and predators (m), as the last step left them."""
        return np.array(self._flat_positions()).reshape(N_AGENTS, 2)

    def agent_velocities(self) -> np.ndarray:
        """(4, 2) float64 velocities of the prey and predators (m/s, capped at `max_speed`)."""
        return np.array([self._capped_velocity(b) for b in self._c_bodies], dtype=np.float64)

    def agent_state(self) -> list[float]:
        """`agent_positions` and `agent_velocities` flattened, as Python floats (16 numbers)."""
        return self._flat_positions() + [v for b in self._c_bodies
                                         for v in self._capped_velocity(b)]

    def positions(self) -> np.ndarray:
        """(6, 2) float64 positions, rows prey, predators 0-2, obstacles 0-1 (m)."""
        return np.concatenate([self.agent_positions(), self._obstacles])

    def velocities(self) -> np.ndarray:
        """(6, 2) float64 velocities, rows as in `positions` (obstacles are static: zero) (m/s)."""
        return np.concatenate([self.agent_velocities(), np.zeros((N_OBSTACLES, 2))])

    def radii(self) -> np.ndarray:
        """(6,) float64 radii, rows as in `positions` (m)."""
        return radii(self.config)


def step_worlds(worlds: list[PhysicsWorld], targets: np.ndarray, handles: np.ndarray,
                log: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """`PhysicsWorld.step` of every world, with the same bits: the Chipmunk calls of all worlds
    in one C loop where the worlds were built in `sim._chipmunk_loops`, else world after world.

    Args:
        worlds: N worlds of one config.
        targets: (N, 4, 2) float64 target velocities (m/s).
        handles: (N,) uint64 each world's `handle` (0 for one built in Pymunk).
        log: the log the worlds are `attach`ed to, rows in order: the C loop appends the
            targets to it instead of to each world's history.

    Returns:
        (N, 3) bool which predators touched the prey at any substep, and (N, 10) float64 rows
        of `PhysicsWorld.step`'s numbers.
    """
    targets = np.array(targets, dtype=np.float64)  # the worlds' histories keep its rows
    if targets.shape != (len(worlds), N_AGENTS, 2):
        raise ValueError(f"step_worlds takes (N, 4, 2) targets for N = {len(worlds)} worlds, "
                         f"got {targets.shape}")
    handles = np.ascontiguousarray(handles, dtype=np.uint64)  # held until the call ends
    if _chipmunk_loops is None or not worlds or not handles.all():
        steps = [w.step(t) for w, t in zip(worlds, targets.tolist(), strict=True)]
        return (np.array([h for h, _ in steps], dtype=bool).reshape(-1, N_PREDATORS),
                np.array([f for _, f in steps]).reshape(-1, 2 * N_AGENTS + 2))
    config = worlds[0].config
    out = np.empty((len(worlds), 2 * N_AGENTS + 2))
    hits = np.empty((len(worlds), N_PREDATORS), dtype=bool)
    _chipmunk_loops.step_worlds(len(worlds), handles.ctypes.data, targets.ctypes.data,
                                config.substeps, worlds[0]._substep_dt, out.ctypes.data,
                                hits.ctypes.data)
    log.append(targets)
    v = out[:, 2 * N_AGENTS:]  # `_capped_velocity`, the same operations elementwise
    speed2, cap2 = v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1], config.max_speed**2
    over = speed2 > cap2
    if over.any():
        v[over] *= np.sqrt(cap2 / speed2[over])[:, None]
    return hits, out


WALL_RADIUS = 1.0
"""The radius of the walls' segments (m): walls 2 m thick whose inner faces lie at
+-half_size."""


@functools.cache
def _walls_flat(config: WorldConfig) -> tuple[float, ...]:
    """The walls as `_chipmunk_loops.build_world` takes them: ax, ay, bx, by, r each."""
    return tuple(v for a, b in _wall_ends(config) for v in (*a, *b, WALL_RADIUS))


def _wall_ends(config: WorldConfig) -> tuple[tuple[tuple[float, float], ...], ...]:
    """The four walls' segments, their ends at the centre line of each wall (m)."""
    h, w = config.half_size, WALL_RADIUS
    return (((-h - w, -h - w), (h + w, -h - w)), ((h + w, -h - w), (h + w, h + w)),
            ((h + w, h + w), (-h - w, h + w)), ((-h - w, h + w), (-h - w, -h - w)))


class PlanningWorld:
    """One layout's planning world: each `step_from` is the step that a world freshly built at
    the given positions, at rest, would take:

        PlanningWorld(config, obstacles).step_from(p, targets)
            == PhysicsWorld(config, p, 0, obstacles, no contact).step(targets)'s positions,

    bit for bit, whatever was asked before. A Pymunk space that only moves its bodies keeps
    state the positions do not hold (the solver's cached contacts, the broad phase's tree and
    its stamps, the bodies' pending corrections), so a planning world placed anew and stepped
    would answer by its own past; here every step gets new bodies in a new Chipmunk space (in
    `plan_steps`'s C loop, a space that every row leaves empty, which moves them as a new one
    does and costs less to fill than one costs to build), and only the static shapes are
    kept. Built with Chipmunk's C calls directly: the same
    objects with the same settings as `PhysicsWorld`, at about a sixth of the cost of
    building one (no collision handler: it counts contacts and changes no motion).

    Args:
        config: the world's constants.
        obstacle_positions: (2, 2) centres of the obstacles (m).
    """

    def __init__(self, config: WorldConfig, obstacle_positions: np.ndarray) -> None:
        self.config = config
        self._substep_dt = config.dt / config.substeps
        # Chipmunk's shapes start frictionless and inelastic, as `PhysicsWorld` sets them.
        self._static = ffi.gc(lib.cpBodyNewStatic(), lib.cpBodyFree)
        shapes = [lib.cpCircleShapeNew(self._static, config.obstacle_radius, (x, y))
                  for x, y in np.asarray(obstacle_positions, dtype=np.float64).tolist()]
        shapes += [lib.cpSegmentShapeNew(self._static, a, b, WALL_RADIUS)
                   for a, b in _wall_ends(config)]
        self._static_shapes = [ffi.gc(shape, lib.cpShapeFree) for shape in shapes]
        self.obstacles = np.asarray(obstacle_positions, dtype=np.float64).copy()
        """(2, 2) the obstacles' centres (m)."""
        self.statics = (_address(self._static), *map(_address, self._static_shapes))
        """The static body's and shapes' addresses, for `plan_steps`."""

    def step_from(self, agent_positions: list[float], targets: list[list[float]]) -> list[float]:
        """The prey's and predators' positions (8 numbers, m) after one step with `targets`,
        from [x_prey, y_prey, x_0, y_0, ...] (m) at rest."""
        config = self.config
        space = lib.cpSpaceNew()
        # The agents' bodies and shapes are new too: a body taken out of a stepped space keeps
        # hidden state.
        bodies = [lib.cpBodyNew(config.agent_mass, math.inf) for _ in range(N_AGENTS)]
        shapes = [lib.cpCircleShapeNew(body, config.agent_radius, (0.0, 0.0)) for body in bodies]
        try:
            lib.cpSpaceSetIterations(space, config.solver_iterations)
            lib.cpSpaceSetCollisionSlop(space, config.collision_slop)
            add_body, add_shape, set_position = (lib.cpSpaceAddBody, lib.cpSpaceAddShape,
                                                 lib.cpBodySetPosition)
            for k in range(N_AGENTS):
                set_position(bodies[k], (agent_positions[2 * k], agent_positions[2 * k + 1]))
                add_body(space, bodies[k])
                add_shape(space, shapes[k])
            add_body(space, self._static)
            for shape in self._static_shapes:
                add_shape(space, shape)
            set_velocity = lib.cpBodySetVelocity
            for body, target in zip(bodies, targets, strict=True):
                set_velocity(body, target)
            space_step, h = lib.cpSpaceStep, self._substep_dt
            for _ in range(config.substeps):
                space_step(space, h)
            flat: list[float] = []
            get_position = lib.cpBodyGetPosition
            for body in bodies:
                p = get_position(body)
                flat += (p.x, p.y)
            remove_shape = lib.cpSpaceRemoveShape
            for shape in self._static_shapes:
                remove_shape(space, shape)
            lib.cpSpaceRemoveBody(space, self._static)
            return flat
        except BaseException:  # the static shapes and body must not stay in a freed space
            for shape in self._static_shapes:
                if lib.cpShapeGetSpace(shape) == space:
                    lib.cpSpaceRemoveShape(space, shape)
            if lib.cpBodyGetSpace(self._static) == space:
                lib.cpSpaceRemoveBody(space, self._static)
            raise
        finally:
            lib.cpSpaceFree(space)  # it reads its bodies, not its shapes: free them after it
            for shape in shapes:
                lib.cpShapeFree(shape)
            for body in bodies:
                lib.cpBodyFree(body)


def plan_steps(worlds: list[PlanningWorld], positions: np.ndarray,
               targets: np.ndarray) -> np.ndarray:
    """`worlds[i].step_from(positions[i], targets[i])` for every i, with the same bits: in one
    C loop where `sim._chipmunk_loops` is built, else one after another.

    Args:
        worlds: M planning worlds of one config (one may come many times).
        positions: (M, 8) float64 the prey's and predators' positions (m), at rest.
        targets: (M, 4, 2) float64 target velocities (m/s).

    Returns:
        (M, 8) float64 the positions after the step (m).
    """
    if _chipmunk_loops is None or not worlds:
        return np.array([w.step_from(p, t) for w, p, t in
                         zip(worlds, positions.tolist(), targets.tolist(), strict=True)]
                        ).reshape(-1, 2 * N_AGENTS)
    config = worlds[0].config
    statics = np.array([w.statics for w in worlds], dtype=np.uintp)  # held until the call ends
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    targets = np.ascontiguousarray(targets, dtype=np.float64)
    if positions.shape != (len(worlds), 2 * N_AGENTS) or targets.shape != (len(worlds),
                                                                            N_AGENTS, 2):
        raise ValueError(f"plan_steps takes (M, 8) positions and (M, 4, 2) targets for M = "
                         f"{len(worlds)} worlds, got {positions.shape} and {targets.shape}")
    out = np.empty((len(worlds), 2 * N_AGENTS))
    _chipmunk_loops.plan_steps(len(worlds), statics.ctypes.data, statics.shape[1] - 1,
                               positions.ctypes.data, targets.ctypes.data,
                               config.solver_iterations, config.collision_slop,
                               config.agent_mass, config.agent_radius, config.substeps,
                               worlds[0]._substep_dt, out.ctypes.data)
    return out


def radii(config: WorldConfig) -> np.ndarray:
    """(6,) float64 radii of the prey, predators 0-2 and obstacles 0-1 (m), as `positions`."""
    return np.array([config.agent_radius] * N_AGENTS + [config.obstacle_radius] * N_OBSTACLES)
