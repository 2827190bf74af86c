"""Record the online experiment (`detection.experiment.run_interval`) into a rerun `.rrd` file.

`ExperimentRecorder` is an observer of `run_interval` / `run_experiment`: called with each
`EpisodeRecord`, it records the first `record_runs` runs of every detector, each world under a
prefix of its own, `P = ROOT/interval_I/DETECTOR/run_R` (ROOT: "evaluate" by default). The
episodes themselves (bodies, vision, actions, rewards, collisions, the exact `P/state`) go through
`viz.recording.Recorder`, so every entity of that module's table exists under P as well, with
the `step` timeline continuing across the episodes of a run and the `episode` timeline counting
them. The experiment adds, once per episode:

| entity                 | content                                                            |
|------------------------|--------------------------------------------------------------------|
| P/belief               | Scalars, one series per predator policy: the belief after the      |
|                        | episode's update (float64, exact)                                  |
| P/policy               | Scalars, 3 series: the true policy, the response played, and the   |
|                        | detector's verdict (argmax of the belief), as policy indices        |
| P/signals/u            | Scalars: the episodic reward u                                     |
| P/signals/w, P/signals/q | Scalars: reconstruction accuracy w and planning similarity q,    |
|                        | only in episodes where the detector needed them (never NaN)        |
| P/novel                | Scalars: the detector's "none of these" flag after the episode's   |
|                        | update (1 flagged, 0 not), beside the belief                        |
| P/detection            | AnyValues, exact: `belief` (4 float64), `true` (-1: an opponent    |
|                        | the library never met), `played`, `detected` (int64), `correct`,   |
|                        | `novel` (bool), `reward`, `accuracy`,                              |
|                        | `similarity` (float64, NaN where not computed), `caught` (bool),   |
|                        | `start` (12 float64: the bodies' positions before the first step)  |
| P/log                  | TextLog: a line per episode with the outcome (beside the rollout's)|
| P/planning/real        | LineStrips2D: the prey's real trajectory, start included           |
| P/planning/predicted   | LineStrips2D: the prey's trajectory in the parallel planning world |
| P/planning             | AnyValues, exact: `predicted` ((T, 2) float64 prey positions of the|
|                        | planning world after each step)                                    |
| P/belief_step          | Scalars, step-level detectors only: the belief after every step    |
| P/policy_step          | Scalars, step-level detectors only: the response at every step     |
| P/novel_step           | Scalars, step-level detectors only: the flag after every step      |
| P/planning/synced      | Points2D, at each step of a detector that plans in the synced      |
|                        | world (step-level): where each seen predator would be after each   |
|                        | of its five moves, beside the real bodies                          |
| P/search/rollouts      | LineStrips2D, at each step of a searching detector (`--search`):   |
|                        | the prey's path in each of the 5 M rollouts, beside the real world |
| P/search/values        | Scalars, 5 series: the search's value of each move at every step   |
| P/search/trusted       | Scalars: 1 where the search's move replaced the response's         |

The `P/planning` entities exist only for worlds whose detector plays the planning method
(Bayes-Lab: `played.start_worlds`). Timing: what is known only once an episode is over (belief,
policies, signals, log line) sits at the episode's last step on the `step` timeline; the two
trajectories sit at its first step, so that the viewer draws them while the episode plays. On
the `episode` timeline everything of episode e sits at e, where e counts the episodes recorded
under P (the experiment's own episode index when the recorder observes a run from its start).

Nothing is logged per step one call at a time: episodes and their outcomes wait in memory and go
out in columns (`send_columns`), one call per entity for a batch of episodes. The file appears
atomically when the recorder is closed (temporary file and rename, as `Recorder` does).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Self

import numpy as np
import rerun as rr

from detection.detectors import UNKNOWN
from sim.actions import ACTION_NAMES
from sim.config import DEFAULT_CONFIG, WorldConfig
from sim.opponents import OPPONENT_NAMES
from sim.physics import N_BODIES
from viz.recording import (
    PREY_COLOR,
    Episode,
    Recorder,
    _any,
    _offsets,
    normalize_prefix,
)

if TYPE_CHECKING:  # viz -> detection is allowed, but only the type is needed here
    from detection.experiment import EpisodeRecord

PLANNING_COLOR = (255, 160, 0, 255)
SEARCH_COLOR = (120, 200, 255, 160)
REAL_TRACK_COLOR = PREY_COLOR
POLICY_SERIES = ("true", "played", "detected")
SIGNAL_NAMES = {"signals/u": "u: episodic reward", "signals/w": "w: reconstruction accuracy",
                "signals/q": "q: planning similarity (MSE)"}


@dataclass(frozen=True)
class _Outcome:
    """What one world's episode adds to the recording beyond the rollout itself."""

    index: int
    """The episode's index under its prefix (the `episode` timeline)."""
    first: int
    """Its first and last step on the `step` timeline."""
    last: int
    belief: np.ndarray
    true: int
    played: int
    detected: int
    reward: float
    caught: bool
    accuracy: float
    similarity: float
    start: np.ndarray
    """(6, 2) float64 positions before the first step."""
    predicted: np.ndarray | None
    """(T, 2) float64 prey positions of the planning world after each step, or None."""
    real: np.ndarray | None
    """(T + 1, 2) float64 real prey positions, start included, where `predicted` is given."""
    step_beliefs: np.ndarray | None = None
    """(T, n_types) a step-level detector's belief after every step, or None."""
    step_policies: np.ndarray | None = None
    """(T,) the response at every step, with `step_beliefs`."""
    synced: np.ndarray | None = None
    """(T, 3, 5, 2) the synced planning world's predictions (NaN: none), or None."""
    novel: bool = False
    """The detector's "none of these" flag after the episode."""
    step_novel: np.ndarray | None = None
    """(T,) the flag after every step, with `step_beliefs`."""
    search_values: np.ndarray | None = None
    """(T, 5) the search's value of each move at every step, or None."""
    search_trusted: np.ndarray | None = None
    """(T,) where the search's move replaced the response's, with `search_values`."""
    search_paths: np.ndarray | None = None
    """(T, 5 M, L + 1, 2) the prey's rolled positions, with `search_values`."""


def _every_step(outcomes: list[_Outcome], lengths: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The `step` and `episode` timeline values of every step of the outcomes' episodes (each
    of `lengths` steps)."""
    return (np.concatenate([o.first + np.arange(n) for o, n in zip(outcomes, lengths,
                                                                   strict=True)]),
            np.concatenate([np.full(n, o.index) for o, n in zip(outcomes, lengths, strict=True)]))


def _searched(search: Any, w: int) -> dict[str, np.ndarray | None]:
    """World w's search fields of an `_Outcome`, from a record's `SearchTrace` (or None)."""
    if search is None:
        return {}
    return {"search_values": np.asarray(search.values[w], np.float64).copy(),
            "search_trusted": np.asarray(search.trusted[w], bool).copy(),
            "search_paths": np.asarray(search.paths[w], np.float64).copy()}


def _scalars(values: np.ndarray, rows: int, per_row: int = 1) -> list[rr.ComponentColumn]:
    """A `Scalars` column of `rows` rows, `per_row` float64 values each."""
    return [rr.ComponentColumn(rr.Scalars.descriptor_scalars(), rr.components.ScalarBatch(
        np.asarray(values, dtype=np.float64).reshape(-1)), offsets=_offsets(rows, per_row))]


class ExperimentRecorder:
    """Records the first runs of every detector of the online experiment into one `.rrd` file.

    An observer for `detection.experiment.run_interval` (and `run_experiment` with one worker):
    call it with every `EpisodeRecord`; close it (or leave its `with` block) to finish the file.
    Leaving the `with` block by an exception deletes the temporary file instead.

    Args:
        path: the `.rrd` file to write (its folder is created if needed).
        record_runs: runs 0..record_runs-1 of every detector are recorded; the others skipped.
        config: the world's constants (arena size, radii, vision radius, episode length).
        prefix: the root of the entity paths.
        names: the predator policies, in belief order (the names of the belief's series).
        application_id: rerun's application id.
        recording_id: rerun's recording id (deterministic by default, as `Recorder`'s).
        batch_episodes: episodes of a world that wait in memory before they are sent.

    Example:
        >>> with ExperimentRecorder("runs/evaluate.rrd", record_runs=1) as recorder:
        ...     run_interval(library, config, 10, observers=[recorder])
    """

    def __init__(self, path: str | os.PathLike[str], *, record_runs: int = 1,
                 config: WorldConfig = DEFAULT_CONFIG, prefix: str = "evaluate",
                 names: Sequence[str] = OPPONENT_NAMES, application_id: str = "bayes-lab",
                 recording_id: str | None = None, batch_episodes: int = 50) -> None:
        if record_runs < 1:
            raise ValueError(f"record_runs must be at least 1, got {record_runs}")
        if batch_episodes < 1:
            raise ValueError(f"batch_episodes must be at least 1, got {batch_episodes}")
        self.record_runs = record_runs
        self.prefix = normalize_prefix(prefix)
        self.names = tuple(names)
        self.batch_episodes = batch_episodes
        # The rollout part goes through Recorder; its step batches match ours, so both send
        # at about the same episodes.
        self._recorder = Recorder(path, prefix=self.prefix, config=config,
                                  application_id=application_id, recording_id=recording_id,
                                  batch_steps=batch_episodes * config.episode_steps)
        self._radii = self._recorder.radii
        self._pending: dict[str, list[_Outcome]] = {}
        self._styled: set[str] = set()  # entities whose static style is logged
        self.episodes_recorded = 0
        """World-episodes recorded so far (all prefixes)."""

    @property
    def path(self) -> Path:
        """The `.rrd` file (it exists once the recorder is closed)."""
        return self._recorder.path

    def _name(self, true: int) -> str:
        """A type's name; UNKNOWN: an opponent the library never met."""
        return "unknown" if true == UNKNOWN else self.names[true]

    def world_prefix(self, interval: int, detector: str, run: int) -> str:
        """The entity-path prefix of one recorded world."""
        return f"{self.prefix}/interval_{interval}/{detector}/run_{run}"

    # -- lifecycle -----------------------------------------------------------------------------

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def send_provenance(self, provenance: dict[str, Any]) -> None:
        """Store where the recording came from as its property (`Recorder.send_provenance`)."""
        self._recorder.send_provenance(provenance)

    def close(self) -> Path:
        """Send what is pending, finish the file and move it to `path`; returns `path`.

        Idempotent. If sending fails, the temporary file is deleted and the error raised.
        """
        try:
            self.flush()
        except BaseException:
            self.abort()
            raise
        return self._recorder.close()

    def abort(self) -> None:
        """Stop writing and delete the temporary file; `path` is left untouched."""
        self._pending.clear()
        self._recorder.abort()

    def flush(self) -> None:
        """Send every pending episode to the file now."""
        for p, outcomes in self._pending.items():
            if outcomes:
                self._send(p, outcomes)
        self._pending = {p: [] for p in self._pending}
        self._recorder.flush()

    # -- observing -----------------------------------------------------------------------------

    def __call__(self, record: EpisodeRecord) -> None:
        """Record the episode of every world of `record` whose run is below `record_runs`."""
        played = record.played
        runs = np.asarray(record.runs)
        beliefs = np.asarray(record.beliefs, dtype=np.float64)
        if beliefs.ndim != 2 or beliefs.shape[1] != len(self.names):
            raise ValueError(f"the beliefs have shape {beliefs.shape}, expected (N, "
                             f"{len(self.names)}) for the policies {', '.join(self.names)}")
        planning = record.signals.get("planning_prey_positions")
        planned_row = ({} if planning is None else
                       {int(w): m for m, w in enumerate(np.asarray(played.start_worlds))})
        signals = record.signals
        accuracy = signals.get("accuracy")
        similarity = signals.get("similarity")
        for w in np.flatnonzero(runs < self.record_runs).tolist():
            true, policy = int(record.true_types[w]), int(record.policies[w])
            prefix = self.world_prefix(record.interval, record.detectors[w], int(runs[w]))
            # Copies, not views: a view would keep the whole (T, N, ...) batch alive while the
            # episode waits to be sent.
            episode = Episode(
                positions=played.positions[1:, w].copy(), radii=self._radii,
                vision=played.vision[1:, w].copy(),
                prey_actions=played.actions[:, w].astype(np.int64),
                predator_actions=played.predator_actions[:, w].astype(np.int64),
                rewards=played.rewards[:, w].astype(np.float64),
                collisions=played.collisions[:, w].copy(), opponent=self._name(true))
            _, first = self._recorder.written(prefix)
            index = self._recorder.write_episode(episode, prefix=prefix, run=int(runs[w]))
            m = planned_row.get(w)
            outcomes = self._pending.setdefault(prefix, [])
            outcomes.append(_Outcome(
                index=index, first=first, last=first + episode.steps - 1,
                belief=beliefs[w].copy(), true=true, played=policy,
                detected=int(beliefs[w].argmax()), reward=float(signals["reward"][w]),
                caught=bool(signals["caught"][w]),
                accuracy=math.nan if accuracy is None else float(accuracy[w]),
                similarity=math.nan if similarity is None else float(similarity[w]),
                start=played.positions[0, w].copy(),
                predicted=None if m is None else np.asarray(planning[:, m], np.float64).copy(),
                real=None if m is None else played.positions[:, w, 0].copy(),
                step_beliefs=(None if record.step_beliefs is None
                              else np.asarray(record.step_beliefs[w], np.float64).copy()),
                step_policies=(None if record.step_policies is None
                               else np.asarray(record.step_policies[w], np.int64).copy()),
                synced=(None if record.synced is None or np.isnan(record.synced[w]).all()
                        else np.asarray(record.synced[w], np.float64).copy()),
                novel=bool(record.novel is not None and record.novel[w]),
                step_novel=(None if record.step_novel is None
                            else np.asarray(record.step_novel[w], bool).copy()),
                **_searched(record.search, w)))
            self.episodes_recorded += 1
            if len(outcomes) >= self.batch_episodes:
                self._send(prefix, outcomes)
                self._pending[prefix] = []

    # -- writing -------------------------------------------------------------------------------

    def _style(self, p: str, leaf: str) -> None:
        """Log the series names or colours of `p/leaf` the first time it receives data.

        Only then: a styled entity without data (w of a detector that never computes it)
        would clutter the viewer's tree.
        """
        entity = f"{p}/{leaf}"
        if entity in self._styled:
            return
        self._styled.add(entity)
        if leaf == "belief":
            style = rr.SeriesLines(names=list(self.names))
        elif leaf == "policy":
            style = rr.SeriesPoints(names=list(POLICY_SERIES),
                                    markers=["circle", "cross", "diamond"])
        elif leaf in SIGNAL_NAMES:
            style = rr.SeriesLines(names=[SIGNAL_NAMES[leaf]])
        elif leaf == "planning/real":
            style = rr.LineStrips2D.from_fields(colors=[REAL_TRACK_COLOR], radii=[0.02],
                                                labels=["real prey"])
        elif leaf == "planning/predicted":
            style = rr.LineStrips2D.from_fields(colors=[PLANNING_COLOR], radii=[0.02],
                                                labels=["planning world"])
        elif leaf == "belief_step":
            style = rr.SeriesLines(names=list(self.names))
        elif leaf in ("novel", "novel_step"):
            style = rr.SeriesLines(names=["none of these"])
        elif leaf == "policy_step":
            style = rr.SeriesPoints(names=["played"], markers=["cross"])
        elif leaf == "planning/synced":
            style = rr.Points2D.from_fields(colors=[PLANNING_COLOR], radii=[0.03])
        elif leaf == "search/rollouts":
            style = rr.LineStrips2D.from_fields(colors=[SEARCH_COLOR], radii=[0.01])
        elif leaf == "search/values":
            style = rr.SeriesLines(names=list(ACTION_NAMES))
        elif leaf == "search/trusted":
            style = rr.SeriesPoints(names=["search's move"], markers=["cross"])
        else:
            return  # no style of its own (AnyValues, TextLog)
        self._recorder.log_static(entity, style)

    def _send(self, p: str, outcomes: list[_Outcome]) -> None:
        """Send the outcomes of prefix `p`: one call per entity for all of them."""
        def send(leaf: str, indexes: list[rr.TimeColumn], columns: Any) -> None:
            self._style(p, leaf)
            self._recorder.send_columns(f"{p}/{leaf}", indexes, columns)

        n = len(outcomes)
        index = np.array([o.index for o in outcomes], dtype=np.int64)

        def times(rows: np.ndarray | slice = slice(None), *,
                  at_start: bool = False) -> list[rr.TimeColumn]:
            step = np.array([o.first if at_start else o.last for o in outcomes], dtype=np.int64)
            return self._recorder.time_columns(p, step[rows], index[rows])

        end = times()
        beliefs = np.array([o.belief for o in outcomes], dtype=np.float64)
        policies = np.array([(o.true, o.played, o.detected) for o in outcomes], dtype=np.int64)
        rewards = np.array([o.reward for o in outcomes])
        accuracy = np.array([o.accuracy for o in outcomes])
        similarity = np.array([o.similarity for o in outcomes])
        send("belief", end, _scalars(beliefs, n, beliefs.shape[1]))
        novel = np.array([o.novel for o in outcomes])
        send("novel", end, _scalars(novel, n))
        send("policy", end, _scalars(policies, n, len(POLICY_SERIES)))
        send("signals/u", end, _scalars(rewards, n))
        for leaf, values in (("w", accuracy), ("q", similarity)):
            rows = np.flatnonzero(~np.isnan(values))  # a NaN would break the plotted line
            if len(rows):
                send(f"signals/{leaf}", times(rows), _scalars(values[rows], len(rows)))
        starts = np.array([o.start for o in outcomes], dtype=np.float64)
        send("detection", end, [
            _any("belief", beliefs.reshape(-1), beliefs.shape[1]),
            _any("true", policies[:, 0]), _any("played", policies[:, 1]),
            _any("detected", policies[:, 2]),
            _any("correct", np.where(policies[:, 0] == UNKNOWN, novel,
                                     policies[:, 2] == policies[:, 0])),
            _any("novel", novel),
            _any("reward", rewards), _any("caught", np.array([o.caught for o in outcomes])),
            _any("accuracy", accuracy), _any("similarity", similarity),
            _any("start", starts.reshape(-1), 2 * N_BODIES)])
        names = self.names
        lines = [f"episode {o.index}: true {self._name(o.true)}, played {names[o.played]}, "
                 f"detected {names[o.detected]} (belief {o.belief[o.detected]:.2f})"
                 + (", none of these" if o.novel else "") + f", u {o.reward:.2f}"
                 + ("" if math.isnan(o.accuracy) else f", w {o.accuracy:.3f}")
                 + ("" if math.isnan(o.similarity) else f", q {o.similarity:.4f}")
                 for o in outcomes]
        send("log", end, rr.TextLog.columns(text=lines, level=["INFO"] * n))

        planned = np.array([o.predicted is not None for o in outcomes])
        if planned.any():
            rows = np.flatnonzero(planned)
            chosen = [outcomes[k] for k in rows.tolist()]
            start = times(rows, at_start=True)
            predicted = np.array([o.predicted for o in chosen], dtype=np.float64)  # (M, T, 2)
            steps = predicted.shape[1]
            real = np.array([o.real for o in chosen], dtype=np.float64)  # (M, T + 1, 2)
            # Both strips begin where the episode began: the planning world is a fork of it.
            send("planning/real", start, rr.LineStrips2D.columns(strips=list(real)))
            send("planning/predicted", start, rr.LineStrips2D.columns(
                strips=list(np.concatenate([real[:, :1], predicted], axis=1))))
            send("planning", start, [_any("predicted", predicted.reshape(-1), 2 * steps)])

        stepwise = [o for o in outcomes if o.step_beliefs is not None]
        if stepwise:
            self._send_steps(p, stepwise, send)
        searched = [o for o in outcomes if o.search_values is not None]
        if searched:
            self._send_search(p, searched, send)

    def _send_steps(self, p: str, outcomes: list[_Outcome], send: Any) -> None:
        """The step-level entities of prefix `p`: the belief and the response at every step,
        and the synced planning world's predictions where there are some."""
        steps, index = _every_step(outcomes, [len(o.step_beliefs) for o in outcomes])
        at = self._recorder.time_columns(p, steps, index)
        beliefs = np.concatenate([o.step_beliefs for o in outcomes])
        send("belief_step", at, _scalars(beliefs, len(steps), beliefs.shape[1]))
        policies = np.concatenate([o.step_policies for o in outcomes]).astype(np.float64)
        send("policy_step", at, _scalars(policies, len(steps)))
        novel = np.concatenate([np.zeros(len(o.step_beliefs), bool) if o.step_novel is None
                                else o.step_novel for o in outcomes])
        send("novel_step", at, _scalars(novel, len(steps)))
        if any(o.synced is not None for o in outcomes):
            points = np.concatenate([  # (steps, 15, 2), NaN where nothing was planned
                np.full((len(o.step_beliefs), 15, 2), np.nan) if o.synced is None
                else o.synced.reshape(len(o.synced), -1, 2) for o in outcomes])
            known = ~np.isnan(points[..., 0])
            rows = np.flatnonzero(known.any(axis=1))
            send("planning/synced", self._recorder.time_columns(p, steps[rows], index[rows]),
                 rr.Points2D.columns(positions=points[known]).partition(
                     known[rows].sum(axis=1)))

    def _send_search(self, p: str, outcomes: list[_Outcome], send: Any) -> None:
        """The search's entities of prefix `p` at every step: its rollouts, values and trust."""
        at = self._recorder.time_columns(
            p, *_every_step(outcomes, [len(o.search_values) for o in outcomes]))
        values = np.concatenate([o.search_values for o in outcomes])
        steps = len(values)
        send("search/values", at, _scalars(values, steps, values.shape[1]))
        trusted = np.concatenate([o.search_trusted for o in outcomes])
        send("search/trusted", at, _scalars(trusted, steps))
        paths = np.concatenate([o.search_paths for o in outcomes])  # (steps, 5 M, L + 1, 2)
        send("search/rollouts", at, rr.LineStrips2D.columns(
            strips=list(paths.reshape(-1, *paths.shape[2:]))).partition(
                np.full(steps, paths.shape[1])))

