"""Record rollouts of the predator-prey world into a rerun `.rrd` file, headlessly.

Collect one episode step by step in an `EpisodeBuffer`, then hand the finished `Episode` to a
`Recorder`, which sends episodes to the file in columns (`send_columns`: one call per entity for
a batch of episodes, never one per step) on two timelines: `step` (the global step index under
the prefix) and `episode` (the episode's index). The recorder never spawns or connects to a
viewer; open the file with `rerun FILE.rrd` (see `viz.replay`).

Entity tree under a caller-given prefix P (several runs or detectors can share one file, each
under its own prefix, with their own step and episode counters):

| entity              | content                                                               |
|---------------------|-----------------------------------------------------------------------|
| P/arena/walls       | static LineStrips2D: the walls' inner faces at +-half_size            |
| P/arena/obstacles   | Points2D, the 2 obstacles (static radii), one row per episode at its  |
|                     | first step: the layout is drawn anew at every reset                   |
| P/agents            | Points2D per step: prey, predators 0-2 (static labels and true radii);|
|                     | a predator the prey cannot see is drawn translucent                   |
| P/agents/vision     | Ellipses2D per step: the prey's vision circle (static radius)         |
| P/reward            | Scalars per step: the prey's reward (float64, exact)                  |
| P/collisions        | Scalars per step: how many predators touched the prey                 |
| P/actions/prey      | Scalars per step: the prey's action index (`sim.actions`)             |
| P/actions/predators | Scalars per step, 3 series: the predators' action indices             |
| P/state             | AnyValues per step, exact: `positions` (12 float64: x, y of prey,     |
|                     | predators 0-2, obstacles 0-1), `vision` and `collisions` (3 bool)     |
| P/episode           | AnyValues, one row per episode: `opponent`, `seed` (-1: unknown),     |
|                     | `steps`, `return`, `radii` (6 float64)                                |
| P/log               | TextLog, one line per episode                                         |

Rerun's visual types store positions as float32; `P/state` keeps the exact float64 values, so
that `viz.replay.read_episodes` gives back precisely what the rollout produced.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import gymnasium as gym
import numpy as np
import pyarrow as pa
import rerun as rr

from learning.infra.files import AtomicTarget
from sim.config import DEFAULT_CONFIG, WorldConfig
from sim.physics import N_AGENTS, N_BODIES, N_OBSTACLES, N_PREDATORS, radii

STEP_TIMELINE = "step"
EPISODE_TIMELINE = "episode"
RUN_TIMELINE = "run"
"""Set for the episodes of an experiment run (`write_episode(..., run=R)`)."""
AGENT_LABELS = ("prey", "predator 0", "predator 1", "predator 2")

PREY_COLOR = (40, 140, 255, 255)
PREDATOR_COLOR = (230, 50, 40, 255)
HIDDEN_PREDATOR_COLOR = (230, 50, 40, 70)  # translucent: outside the prey's vision radius
OBSTACLE_COLOR = (140, 140, 140, 255)
WALL_COLOR = (200, 200, 200, 255)
VISION_COLOR = (40, 140, 255, 120)


def pack_rgba(color: tuple[int, int, int, int]) -> np.uint32:
    """An RGBA colour (0-255 each) as rerun's packed uint32."""
    r, g, b, a = color
    return np.uint32((r << 24) | (g << 16) | (b << 8) | a)  # rerun's packed 0xRRGGBBAA


_PREY_RGBA = pack_rgba(PREY_COLOR)
_PREDATOR_RGBA = pack_rgba(PREDATOR_COLOR)
_HIDDEN_RGBA = pack_rgba(HIDDEN_PREDATOR_COLOR)


def normalize_prefix(prefix: str) -> str:
    """An entity-path prefix in rerun's form: "rollout/" or "/rollout" -> "/rollout".

    Raises:
        ValueError: if the prefix is empty.
    """
    parts = [p for p in prefix.strip().split("/") if p]
    if not parts:
        raise ValueError(f"the entity-path prefix must name at least one part, got {prefix!r}")
    return "/" + "/".join(parts)


@dataclass(frozen=True)
class Episode:
    """One finished episode, step by step (row t: the action of step t and what followed it).

    The arrays are read-only.

    Attributes:
        positions: (T, 6, 2) float64 positions after each step, rows prey, predators 0-2,
            obstacles 0-1 (m).
        radii: (6,) float64 radii of the same bodies (m).
        vision: (T, 3) bool, the predators the prey sees after each step.
        prey_actions: (T,) int64 prey actions.
        predator_actions: (T, 3) int64 predator actions.
        rewards: (T,) float64 prey rewards.
        collisions: (T, 3) bool, the predators in contact with the prey during each step.
        opponent: name of the predators' policy.
        seed: the reset seed of the episode, or None when unknown.
    """

    positions: np.ndarray
    radii: np.ndarray
    vision: np.ndarray
    prey_actions: np.ndarray
    predator_actions: np.ndarray
    rewards: np.ndarray
    collisions: np.ndarray
    opponent: str = ""
    seed: int | None = None

    def __post_init__(self) -> None:
        steps = len(self.positions)
        shapes = {"positions": (steps, N_BODIES, 2), "radii": (N_BODIES,),
                  "vision": (steps, N_PREDATORS), "prey_actions": (steps,),
                  "predator_actions": (steps, N_PREDATORS), "rewards": (steps,),
                  "collisions": (steps, N_PREDATORS)}
        for name, shape in shapes.items():
            array = np.asarray(getattr(self, name))
            if array.shape != shape:
                raise ValueError(f"Episode.{name} must have shape {shape}, got {array.shape}")
            array = array.view()  # read-only view: the caller's array stays writable
            array.flags.writeable = False
            object.__setattr__(self, name, array)

    @property
    def steps(self) -> int:
        """Number of steps T."""
        return len(self.positions)

    @property
    def total_reward(self) -> float:
        """The episode's return (undiscounted sum of rewards)."""
        return float(self.rewards.sum())


class EpisodeBuffer:
    """Collects one episode of a `sim.PredatorPreyEnv` (or a wrapper of it), step by step.

    Call `start` after `env.reset`, `add` after every `env.step`, then `finish`. The positions
    are those of `env.unwrapped.world.positions()`: the obstacles' rows are read once at
    `start` (they are static), the agents' at every step (also after a snapshot rebuilt the
    world). Rows are written into arrays sized
    for `config.episode_steps` (grown if an episode runs longer), so `add` allocates nothing.

    Example:
        >>> buffer = EpisodeBuffer()
        >>> _, info = env.reset(seed=3)
        >>> buffer.start(env, info, seed=3)
        >>> _, reward, _, _, info = env.step(action)
        >>> buffer.add(env, action, reward, info)
        >>> episode = buffer.finish()
    """

    def __init__(self) -> None:
        self.opponent = ""
        self.seed: int | None = None
        self._steps = 0
        self._started = False
        self._radii = np.zeros(N_BODIES)
        self._obstacles = np.zeros((N_OBSTACLES, 2))
        self._allocate(0)

    # (attribute, shape of a row, dtype) of the per-step arrays
    _COLUMNS = (("_positions", (N_AGENTS, 2), np.float64), ("_vision", (N_PREDATORS,), bool),
                ("_prey_actions", (), np.int64), ("_predator_actions", (N_PREDATORS,), np.int64),
                ("_rewards", (), np.float64), ("_collisions", (N_PREDATORS,), bool))

    def _allocate(self, capacity: int) -> None:
        """(Re)size the per-step arrays, keeping the rows collected so far."""
        for name, shape, dtype in self._COLUMNS:
            new = np.zeros((capacity, *shape), dtype=dtype)
            old = getattr(self, name, None)
            if old is not None:
                new[: self._steps] = old[: self._steps]
            setattr(self, name, new)

    def start(self, env: gym.Env, info: dict[str, Any] | None = None, *,
              seed: int | None = None) -> None:
        """Begin a new episode (drops any steps collected so far).

        Args:
            env: the env just reset.
            info: the info dict `reset` returned (its `opponent` names the predators' policy).
            seed: the seed given to `reset`, stored with the episode.
        """
        unwrapped = env.unwrapped
        world = unwrapped.world
        self._steps = 0
        steps = getattr(getattr(unwrapped, "config", None), "episode_steps", 0)
        if len(self._rewards) < steps:
            self._allocate(steps)
        self._started = True
        self._radii = world.radii()
        self._obstacles = world.positions()[N_AGENTS:]  # static: read once, not every step
        self.opponent = str((info or {}).get("opponent", getattr(unwrapped, "opponent", "")))
        self.seed = seed

    def add(self, env: gym.Env, action: int, reward: float, info: dict[str, Any]) -> None:
        """Record one step: the action taken, the reward and info it gave, the new positions."""
        if not self._started:
            raise RuntimeError("call EpisodeBuffer.start() after env.reset() first")
        t = self._steps
        if t == len(self._rewards):
            self._allocate(max(2 * t, 16))
        self._positions[t] = env.unwrapped.world.agent_positions()
        self._vision[t] = info["vision"]  # row assignment copies: info may hold views
        self._prey_actions[t] = action
        self._predator_actions[t] = info["predator_actions"]
        self._rewards[t] = reward
        self._collisions[t] = info["collisions"]
        self._steps = t + 1

    def __len__(self) -> int:
        return self._steps

    def finish(self) -> Episode:
        """The steps collected since `start`, as an immutable `Episode` (a copy)."""
        if not self._started:
            raise RuntimeError("call EpisodeBuffer.start() after env.reset() first")
        n = self._steps
        positions = np.empty((n, N_BODIES, 2))
        positions[:, :N_AGENTS] = self._positions[:n]
        positions[:, N_AGENTS:] = self._obstacles
        return Episode(positions=positions, radii=self._radii.copy(),
                       vision=self._vision[:n].copy(), prey_actions=self._prey_actions[:n].copy(),
                       predator_actions=self._predator_actions[:n].copy(),
                       rewards=self._rewards[:n].copy(), collisions=self._collisions[:n].copy(),
                       opponent=self.opponent, seed=self.seed)


def run_episode(env: gym.Env, policy: Callable[[np.ndarray], int], *, seed: int,
                buffer: EpisodeBuffer | None = None,
                options: dict[str, Any] | None = None) -> float:
    """Play one episode of `env` with `policy`; record it into `buffer` when one is given.

    Args:
        env: a `sim.PredatorPreyEnv` or a wrapper of it.
        policy: maps the prey's observation to an action.
        seed: the reset seed (the start layout and the predators' noise).
        buffer: collects the episode when given (`buffer.finish()` returns it).
        options: passed to `env.reset` (e.g. {"opponent": name}).

    Returns:
        The episode's return.
    """
    obs, info = env.reset(seed=seed, options=options)
    if buffer is not None:
        buffer.start(env, info, seed=seed)
    total, done = 0.0, False
    while not done:
        action = policy(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        if buffer is not None:
            buffer.add(env, action, reward, info)
        total += reward
        done = terminated or truncated
    return total


@dataclass
class _Track:
    """What a recorder knows of one prefix: counters, and the episodes not yet sent."""

    steps: int = 0
    episodes: int = 0
    pending: list[tuple[int, int, Episode]] = field(default_factory=list)
    """(episode index, first global step, episode) of the episodes waiting to be sent."""
    pending_steps: int = 0
    run: int | None = None
    """The experiment run this prefix records (its value on the `run` timeline), if any."""

    def time_columns(self, steps: np.ndarray, episodes: np.ndarray) -> list[rr.TimeColumn]:
        """The `step`, `episode` (and `run`) columns of rows at these steps and episodes."""
        columns = [rr.TimeColumn(STEP_TIMELINE, sequence=steps),
                   rr.TimeColumn(EPISODE_TIMELINE, sequence=episodes)]
        if self.run is not None:
            columns.append(rr.TimeColumn(RUN_TIMELINE, sequence=np.full(len(steps), self.run)))
        return columns


def _offsets(rows: int, per_row: int) -> np.ndarray:
    """Arrow list offsets for `rows` rows of `per_row` values each."""
    return np.arange(0, rows * per_row + 1, per_row, dtype=np.int32)


def _any(name: str, values: np.ndarray | list[str], per_row: int = 1) -> rr.ComponentColumn:
    """An `AnyValues`-style column (no archetype) holding `values` exactly, `per_row` a row."""
    array = pa.array(values)  # an arrow array: rerun stores it as is, dtype included
    return rr.ComponentColumn(name, rr.AnyBatchValue(name, array),
                              offsets=_offsets(len(array) // per_row, per_row))


class Recorder:
    """Writes episodes into one `.rrd` file; the file appears (atomically) on `close`.

    The data go to a temporary file in the output folder, renamed to `path` on `close`, so a
    reader never sees a half-written recording; leaving a `with` block by an exception deletes
    the temporary file instead.

    Episodes are sent in columns, one `send_columns` call per entity for a whole batch of
    episodes: each call costs a fixed ~0.1-0.3 ms, about as much as the physics of 5 steps, so
    episodes wait in memory until `batch_steps` steps are pending (or `flush`/`close`).

    Callers that add entities of their own beside the episodes (`viz.experiment_recording`)
    use `send_columns`, `log_static` and `written` (where the next episode of a prefix starts
    on the `step` timeline).

    Args:
        path: the `.rrd` file to write (its folder is created if needed).
        prefix: default entity-path prefix of the episodes (e.g. "rollout" or "bayes-lab/run0").
        config: the world's constants (arena size, vision radius).
        application_id: rerun's application id.
        recording_id: rerun's recording id; by default derived from the application id and the
            file name (deterministic: no random draw).
        batch_steps: send once at least this many steps are pending (1: every episode at once).

    Example:
        >>> with Recorder("runs/demo.rrd", prefix="rollout") as recorder:
        ...     recorder.write_episode(buffer.finish())
    """

    def __init__(self, path: str | os.PathLike[str], *, prefix: str = "rollout",
                 config: WorldConfig = DEFAULT_CONFIG, application_id: str = "bayes-lab",
                 recording_id: str | None = None, batch_steps: int = 5000) -> None:
        if batch_steps < 1:
            raise ValueError(f"batch_steps must be at least 1, got {batch_steps}")
        self.path = Path(path)
        self.prefix = normalize_prefix(prefix)
        self.config = config
        self.batch_steps = batch_steps
        self._radii = radii(config)
        self._target = AtomicTarget(self.path)  # rerun writes the temporary beside it
        self._tracks: dict[str, _Track] = {}
        self._closed = False
        # A stream of its own (not rerun's global one), so recorders never interfere.
        self._stream = rr.RecordingStream(
            application_id, recording_id=recording_id or f"{application_id}:{self.path.stem}")
        self._stream.save(self._target.tmp)

    # -- lifecycle -----------------------------------------------------------------------------

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def close(self) -> Path:
        """Send what is pending, finish the file and move it to `path`; returns `path`.

        Idempotent. If sending fails, the temporary file is deleted and the error raised.
        """
        if not self._closed:
            try:
                self.flush()
            except BaseException:
                self.abort()
                raise
            self._closed = True
            self._stream.flush()
            self._stream.disconnect()  # closes the file sink, which writes the footer
            self._target.commit()
        return self.path

    def abort(self) -> None:
        """Stop writing and delete the temporary file; `path` is left untouched."""
        if not self._closed:
            self._closed = True
            self._stream.disconnect()
            self._target.discard()

    @property
    def radii(self) -> np.ndarray:
        """(6,) float64 radii of the prey, predators 0-2 and obstacles 0-1, from the config."""
        return self._radii.copy()

    def written(self, prefix: str | None = None) -> tuple[int, int]:
        """(episodes, steps) given to `write_episode` under `prefix` (the default one if None).

        The steps count is the `step` index the next episode under the prefix starts at.
        """
        p = self.prefix if prefix is None else normalize_prefix(prefix)
        track = self._tracks.get(p, _Track())
        return track.episodes, track.steps

    @property
    def episodes_written(self) -> int:
        """Episodes given to `write_episode` under the default prefix."""
        return self._tracks.get(self.prefix, _Track()).episodes

    @property
    def steps_written(self) -> int:
        """Steps given to `write_episode` under the default prefix."""
        return self._tracks.get(self.prefix, _Track()).steps

    # -- writing -------------------------------------------------------------------------------

    def write_episode(self, episode: Episode | EpisodeBuffer, *, prefix: str | None = None,
                      run: int | None = None) -> int:
        """Add one episode to the recording.

        Args:
            episode: the episode (an `EpisodeBuffer` is finished first).
            prefix: entity-path prefix for this episode; the recorder's by default.
            run: the experiment run the prefix records, put on the `run` timeline.

        Returns:
            The episode's index under its prefix (its value on the `episode` timeline).
        """
        if self._closed:
            raise RuntimeError("the recorder is closed")
        if isinstance(episode, EpisodeBuffer):
            episode = episode.finish()
        if episode.steps == 0:
            raise ValueError("cannot record an episode with no steps")
        if not np.array_equal(episode.radii, self._radii):
            raise ValueError("the episode's body radii differ from the recorder's config "
                             f"({episode.radii.tolist()} vs {self._radii.tolist()})")
        p = self.prefix if prefix is None else normalize_prefix(prefix)
        track = self._tracks.get(p)
        if track is None:
            track = self._tracks[p] = _Track(run=run)
            self._write_static(p)
        index = track.episodes
        track.pending.append((index, track.steps, episode))
        track.pending_steps += episode.steps
        track.episodes += 1
        track.steps += episode.steps
        if track.pending_steps >= self.batch_steps:
            self._send_pending(p, track)
        return index

    def time_columns(self, prefix: str, steps: np.ndarray, episodes: np.ndarray
                     ) -> list[rr.TimeColumn]:
        """The `step`, `episode` (and, for an experiment run, `run`) columns of rows of prefix
        `prefix` at these steps and episodes (for callers that add entities of their own)."""
        return self._tracks[normalize_prefix(prefix)].time_columns(steps, episodes)

    def flush(self) -> None:
        """Send every pending episode to the file now."""
        for p, track in self._tracks.items():
            if track.pending:
                self._send_pending(p, track)

    def send_provenance(self, provenance: dict[str, Any]) -> None:
        """Store where the recording came from (`learning.infra.provenance.provenance`) as the
        recording's property `provenance` (one JSON string; `viz.replay.summarize` reads it)."""
        self._stream.send_property("provenance", rr.AnyValues(
            provenance=json.dumps(provenance, sort_keys=True)))

    def send_columns(self, entity: str, indexes: list[rr.TimeColumn], columns: Any) -> None:
        """Send columns to the file's stream (for callers that add entities of their own).

        Args:
            entity: the entity path.
            indexes: the time columns (e.g. `step` and `episode`).
            columns: the component columns, as `rr.RecordingStream.send_columns` takes them.
        """
        if self._closed:
            raise RuntimeError("the recorder is closed")
        # strict: a malformed column raises instead of becoming a logged warning and a gap
        self._stream.send_columns(entity, indexes=indexes, columns=columns, strict=True)

    def log_static(self, entity: str, *archetypes: Any) -> None:
        """Log static data (styles, names) on an entity of the file's stream."""
        if self._closed:
            raise RuntimeError("the recorder is closed")
        self._stream.log(entity, *archetypes, static=True, strict=True)

    def _write_static(self, p: str) -> None:
        """What never changes under a prefix: walls, labels, styles."""
        c, log = self.config, self._stream.log
        h = c.half_size
        log(f"{p}/arena/walls", rr.LineStrips2D([[(-h, -h), (h, -h), (h, h), (-h, h), (-h, -h)]],
                                                 colors=[WALL_COLOR], radii=[0.02]),
            static=True, strict=True)
        # Radii never change: static, so that a step's row holds only positions and colours.
        log(f"{p}/agents", rr.Points2D.from_fields(labels=list(AGENT_LABELS),
                                                   radii=self._radii[:N_AGENTS]),
            static=True, strict=True)
        log(f"{p}/arena/obstacles", rr.Points2D.from_fields(radii=self._radii[N_AGENTS:],
                                                            colors=[OBSTACLE_COLOR]),
            static=True, strict=True)
        log(f"{p}/agents/vision",
            rr.Ellipses2D.from_fields(half_sizes=[(c.vision_radius, c.vision_radius)],
                                      colors=[VISION_COLOR], line_radii=[0.01]),
            static=True, strict=True)
        log(f"{p}/actions/prey", rr.SeriesPoints(names=["prey"]), static=True, strict=True)
        log(f"{p}/actions/predators",
            rr.SeriesPoints(names=list(AGENT_LABELS[1:])), static=True, strict=True)

    def _send_pending(self, p: str, track: _Track) -> None:
        """Send the pending episodes of prefix `p`: one call per entity for all of them."""
        items, track.pending, track.pending_steps = track.pending, [], 0
        episodes = [ep for _, _, ep in items]
        lengths = np.array([ep.steps for ep in episodes])
        rows = int(lengths.sum())
        index = np.array([e for e, _, _ in items], dtype=np.int64)
        first = np.array([g for _, g, _ in items], dtype=np.int64)

        # Once per episode (at its first step): the obstacles, the metadata, a log line.
        heads = track.time_columns(first, index)
        n = len(episodes)
        radii = np.array([ep.radii for ep in episodes], dtype=np.float64)
        obstacles = np.array([ep.positions[0, N_AGENTS:] for ep in episodes])
        self.send_columns(f"{p}/arena/obstacles", heads, [rr.ComponentColumn(
            rr.Points2D.descriptor_positions(),
            rr.components.Position2DBatch(obstacles.reshape(-1, 2)),
            offsets=_offsets(n, N_OBSTACLES))])
        seeds = np.array([-1 if ep.seed is None else ep.seed for ep in episodes], dtype=np.int64)
        returns = np.array([ep.total_reward for ep in episodes])
        self.send_columns(f"{p}/episode", heads, [
            _any("opponent", [ep.opponent for ep in episodes]), _any("seed", seeds),
            _any("steps", lengths.astype(np.int64)), _any("return", returns),
            _any("radii", radii.reshape(-1), N_BODIES)])
        lines = [f"episode {e}: opponent {ep.opponent or '?'}, seed "
                 f"{'?' if ep.seed is None else ep.seed}, steps {ep.steps}, return {r:.2f}"
                 for (e, _, ep), r in zip(items, returns, strict=True)]
        self.send_columns(f"{p}/log", heads, rr.TextLog.columns(text=lines, level=["INFO"] * n))

        # Per step: every row of every pending episode in one call per entity.
        times = track.time_columns(
            np.concatenate([np.arange(g, g + ep.steps) for _, g, ep in items]),
            np.repeat(index, lengths))
        positions = np.concatenate([ep.positions for ep in episodes])
        vision = np.concatenate([ep.vision for ep in episodes])
        collisions = np.concatenate([ep.collisions for ep in episodes])
        prey_actions = np.concatenate([ep.prey_actions for ep in episodes])
        predator_actions = np.concatenate([ep.predator_actions for ep in episodes])
        rewards = np.concatenate([ep.rewards for ep in episodes])

        colors = np.empty((rows, N_AGENTS), dtype=np.uint32)
        colors[:, 0] = _PREY_RGBA
        colors[:, 1:] = np.where(vision, _PREDATOR_RGBA, _HIDDEN_RGBA)
        by_agent = _offsets(rows, N_AGENTS)
        self.send_columns(f"{p}/agents", times, [
            rr.ComponentColumn(rr.Points2D.descriptor_positions(), rr.components.Position2DBatch(
                positions[:, :N_AGENTS].reshape(-1, 2)), offsets=by_agent),
            rr.ComponentColumn(rr.Points2D.descriptor_colors(), rr.components.ColorBatch(
                colors.reshape(-1)), offsets=by_agent),
        ])
        by_step = _offsets(rows, 1)
        self.send_columns(f"{p}/agents/vision", times, [rr.ComponentColumn(
            rr.Ellipses2D.descriptor_centers(), rr.components.Position2DBatch(positions[:, 0]),
            offsets=by_step)])

        def scalars(values: np.ndarray, per_row: int = 1) -> list[rr.ComponentColumn]:
            return [rr.ComponentColumn(rr.Scalars.descriptor_scalars(), rr.components.ScalarBatch(
                values.astype(np.float64).reshape(-1)), offsets=_offsets(rows, per_row))]

        self.send_columns(f"{p}/reward", times, scalars(rewards))
        self.send_columns(f"{p}/collisions", times, scalars(collisions.sum(axis=1)))
        self.send_columns(f"{p}/actions/prey", times, scalars(prey_actions))
        self.send_columns(f"{p}/actions/predators", times, scalars(predator_actions, N_PREDATORS))
        # What the visual entities hold only approximately (float32 positions) or indirectly
        # (vision as colours, collisions as a count); rewards and actions are exact above.
        self.send_columns(f"{p}/state", times, [
            _any("positions", positions.reshape(-1), 2 * N_BODIES),
            _any("vision", vision.reshape(-1), N_PREDATORS),
            _any("collisions", collisions.reshape(-1), N_PREDATORS),
        ])
