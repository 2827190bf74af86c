"""Read back `.rrd` recordings written by `viz.recording.Recorder` (rollouts) and
`viz.experiment_recording.ExperimentRecorder` (the online experiment: `read_episodes` and
`read_detection` per world prefix), and open them in the viewer.

Files are read with `rerun.chunk.RrdReader` (rerun-sdk 0.41). A missing file raises
`FileNotFoundError`; a file that is not a complete rerun recording (truncated, still being
written, or not rerun at all) raises `ValueError`; both with a one-line message, which the
`bayeslab` command prints as one stderr line.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from rerun.chunk import Chunk, RrdReader

from sim.physics import N_BODIES
from viz.recording import EPISODE_TIMELINE, STEP_TIMELINE, Episode, normalize_prefix

_PROPERTIES = "/__properties"  # rerun's own entity for recording properties


def _one_line(error: BaseException) -> str:
    text = str(error).strip()
    text = text.splitlines()[0] if text else type(error).__name__
    head, sep, rest = text.partition(": ")
    # rerun repeats the path ("Failed to read RRD file at PATH: why"); keep the why
    return rest if sep and head.startswith("Failed to read RRD file at") else text


def _open(path: str | os.PathLike[str]) -> RrdReader:
    """An `RrdReader` on a complete recording, or a one-line error."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such recording: {path}")
    if not path.is_file():
        raise ValueError(f"not a file: {path}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            reader = RrdReader(path)
            recordings = reader.recordings()
        except (RuntimeError, ValueError, OSError) as error:
            why = _one_line(error)
            raise ValueError(f"{path} is not a readable rerun recording: {why}") from None
    # The Recorder always ends a file with a footer; none means the file was cut short.
    if any("no footer" in str(w.message) for w in caught):
        raise ValueError(f"{path} is truncated or unfinished (its rerun footer is missing)")
    if not recordings:
        raise ValueError(f"{path} holds no rerun recording")
    return reader


def _chunks(reader: RrdReader) -> Iterator[Chunk]:
    try:
        yield from reader.stream()
    except (RuntimeError, ValueError, OSError) as error:
        raise ValueError(f"cannot read {reader.path}: {_one_line(error)}") from None


def summarize(path: str | os.PathLike[str]) -> dict[str, Any]:
    """What a recording holds.

    Args:
        path: an `.rrd` file.

    Returns:
        A dict with `path`, `application_id`, `recording_id`, `entities` (sorted entity paths),
        `runs` ({prefix: {"steps": n, "episodes": n}} for every prefix a `Recorder` wrote
        episodes under) and the totals over all runs, `steps` and `episodes`.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: the file is not a complete rerun recording.
    """
    reader = _open(path)
    store = reader.recordings()[0]
    entities: set[str] = set()
    runs: dict[str, dict[str, int]] = {}
    provenance = None
    for chunk in _chunks(reader):
        entity = chunk.entity_path
        if entity == f"{_PROPERTIES}/provenance":
            provenance = json.loads(chunk.to_record_batch().column("provenance")[0][0].as_py())
        if entity.startswith(_PROPERTIES):
            continue
        entities.add(entity)
        if chunk.is_static:
            continue
        prefix, _, leaf = entity.rpartition("/")
        if leaf in ("state", "episode") and prefix:
            run = runs.setdefault(prefix, {"steps": 0, "episodes": 0})
            run["steps" if leaf == "state" else "episodes"] += chunk.num_rows
    return {
        "path": str(path),
        "application_id": store.application_id,
        "recording_id": store.recording_id,
        "entities": sorted(entities),
        "runs": dict(sorted(runs.items())),
        "steps": sum(r["steps"] for r in runs.values()),
        "episodes": sum(r["episodes"] for r in runs.values()),
        "provenance": provenance,
    }


def format_summary(summary: dict[str, Any]) -> str:
    """One line describing a `summarize` result."""
    runs = ", ".join(f"{p} ({r['episodes']} episodes, {r['steps']} steps)"
                     for p, r in summary["runs"].items()) or "no episodes"
    made = summary.get("provenance")
    return (f"{summary['path']}: {summary['episodes']} episodes, {summary['steps']} steps, "
            f"{len(summary['entities'])} entities; runs: {runs}"
            + (f"; made by `{made['command']}`" if made else ""))


def _flatten(column: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """A list column with equally long rows as an (N, k) array ((N, k, m) for vectors)."""
    if isinstance(column, pa.ChunkedArray):
        column = column.combine_chunks()
    rows = len(column)
    values = column.flatten()
    if pa.types.is_fixed_size_list(values.type):
        size = values.type.list_size
        flat = values.flatten().to_numpy(zero_copy_only=False)
        return flat.reshape(rows, -1, size)
    return values.to_numpy(zero_copy_only=False).reshape(rows, -1)


def read_component(path: str | os.PathLike[str], entity: str,
                   component: str) -> tuple[np.ndarray, np.ndarray]:
    """The temporal values of one component of one entity, in `step` order.

    Args:
        path: an `.rrd` file.
        entity: the entity path (e.g. "/rollout/agents"; a missing leading "/" is added).
        component: the column name (e.g. "Points2D:positions", "Scalars:scalars", "reward").

    Returns:
        (N,) int64 step indices and (N, k) values ((N, k, 2) for 2-D vectors) as stored:
        float32 for rerun's visual types, the logged dtype for `AnyValues`.

    Raises:
        FileNotFoundError, ValueError: as `summarize`; ValueError also if nothing matches.
    """
    entity = normalize_prefix(entity)
    steps, values = [], []
    for chunk in _chunks(_open(path)):
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names or STEP_TIMELINE not in batch.schema.names:
            continue
        steps.append(batch.column(STEP_TIMELINE).to_numpy())
        values.append(_flatten(batch.column(component)))
    if not steps:
        raise ValueError(f"{path} has no {component!r} on {entity!r} along the step timeline")
    order = np.argsort(np.concatenate(steps), kind="stable")
    return np.concatenate(steps)[order], np.concatenate(values)[order]


def read_static(path: str | os.PathLike[str], entity: str, component: str) -> np.ndarray:
    """The static value of one component of one entity (e.g. the agents' radii), as stored.

    Raises:
        FileNotFoundError, ValueError: as `summarize`; ValueError also if nothing matches.
    """
    entity = normalize_prefix(entity)
    found = None
    for chunk in _chunks(_open(path)):
        if chunk.entity_path == entity and chunk.is_static:
            batch = chunk.to_record_batch()
            if component in batch.schema.names:
                found = _flatten(batch.column(component))[-1]  # the last write wins
    if found is None:
        raise ValueError(f"{path} has no static {component!r} on {entity!r}")
    return found


def read_episodes(path: str | os.PathLike[str], prefix: str = "rollout") -> list[Episode]:
    """The episodes recorded under `prefix`, exactly as the rollout produced them (float64).

    Raises:
        FileNotFoundError, ValueError: as `summarize`; ValueError also if the prefix holds no
            episodes.
    """
    p = normalize_prefix(prefix)
    wanted = {f"{p}/{leaf}": leaf for leaf in ("state", "episode", "reward", "actions/prey",
                                               "actions/predators")}
    batches: dict[str, list[pa.RecordBatch]] = {leaf: [] for leaf in wanted.values()}
    for chunk in _chunks(_open(path)):
        leaf = wanted.get(chunk.entity_path)
        if leaf is not None and not chunk.is_static:
            batches[leaf].append(chunk.to_record_batch())
    if not all(batches.values()):
        raise ValueError(f"{path} holds no complete episodes under {p!r}")

    def table(leaf: str) -> pa.Table:
        parts = batches[leaf]
        return pa.Table.from_batches(parts, schema=parts[0].schema).sort_by(STEP_TIMELINE)

    def values(t: pa.Table, name: str) -> np.ndarray:
        return _flatten(t.column(name))

    state, heads = table("state"), table("episode")
    rewards = values(table("reward"), "Scalars:scalars")[:, 0]
    prey = values(table("actions/prey"), "Scalars:scalars")[:, 0]
    predators = values(table("actions/predators"), "Scalars:scalars")
    if not len(rewards) == len(prey) == len(predators) == state.num_rows:
        raise ValueError(f"{path}: the per-step entities under {p!r} differ in length")
    episode_of_step = state.column("episode").to_numpy()
    positions = values(state, "positions").reshape(-1, N_BODIES, 2)
    vision = values(state, "vision").astype(bool)
    collisions = values(state, "collisions").astype(bool)
    seeds = values(heads, "seed")[:, 0]
    episodes = []
    for k, e in enumerate(heads.column("episode").to_numpy()):
        rows = episode_of_step == e
        episodes.append(Episode(
            positions=positions[rows], radii=values(heads, "radii")[k], vision=vision[rows],
            prey_actions=prey[rows].astype(np.int64),  # small integers: exact in float64
            predator_actions=predators[rows].astype(np.int64), rewards=rewards[rows],
            collisions=collisions[rows], opponent=str(heads.column("opponent")[k][0]),
            seed=None if seeds[k] < 0 else int(seeds[k])))
    return episodes


def viewer_command(path: str | os.PathLike[str]) -> list[str]:
    """The command line that opens `path` in the rerun viewer shipped with rerun-sdk."""
    beside = Path(sys.executable).with_name("rerun")  # the venv's own viewer first
    found = str(beside) if beside.is_file() else shutil.which("rerun")
    return [found, str(path)] if found else [sys.executable, "-m", "rerun", str(path)]


def has_display() -> bool:
    """Whether a graphical display is available (X11 or Wayland)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def replay(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Open a recording: in the viewer when a display exists, else say how to open it.

    The file is checked first (`summarize`), so a bad file fails here with a one-line error
    rather than in the viewer. The viewer runs as a detached process.

    Returns:
        The file's summary.

    Raises:
        FileNotFoundError, ValueError: as `summarize`.
    """
    summary = summarize(path)
    if has_display():
        command = viewer_command(path)
        subprocess.Popen(command, start_new_session=True, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
        print(f"replay: opened {path} in the rerun viewer ({command[0]})")
    else:
        print(f"replay: no display found; open the recording with: rerun {path}")
    print(f"replay: {format_summary(summary)}")
    return summary


def read_detection(path: str | os.PathLike[str], prefix: str) -> dict[str, np.ndarray]:
    """The per-episode outcomes an `ExperimentRecorder` wrote under one world's prefix.

    Args:
        path: an `.rrd` file.
        prefix: the world's prefix (e.g. "evaluate/interval_10/bayes-lab/run_0").

    Returns:
        Arrays with one row per episode, in episode order, exactly as recorded: `episode`
        (int64), `belief` (E, n_types) float64, `true` (-1: an opponent the library never
        met), `played`, `detected` (int64), `correct`, `novel` and `caught` (bool),
        `reward`, `accuracy`, `similarity` (float64, NaN where not
        computed), `start` (E, 6, 2) float64; and, for worlds that ran the planning method,
        `predicted_prey` (E, T, 2) float64, the prey's positions in the planning world.

    Raises:
        FileNotFoundError, ValueError: as `summarize`; ValueError also if the prefix holds no
            outcomes.
    """
    p = normalize_prefix(prefix)
    wanted = {f"{p}/detection": "detection", f"{p}/planning": "planning"}
    batches: dict[str, list[pa.RecordBatch]] = {leaf: [] for leaf in wanted.values()}
    for chunk in _chunks(_open(path)):
        leaf = wanted.get(chunk.entity_path)
        if leaf is not None and not chunk.is_static:
            batch = chunk.to_record_batch()
            if EPISODE_TIMELINE in batch.schema.names:
                batches[leaf].append(batch)
    if not batches["detection"]:
        raise ValueError(f"{path} holds no experiment outcomes under {p!r}")

    def table(leaf: str) -> pa.Table:
        parts = batches[leaf]
        return pa.Table.from_batches(parts, schema=parts[0].schema).sort_by(EPISODE_TIMELINE)

    outcomes = table("detection")
    out: dict[str, np.ndarray] = {"episode": outcomes.column(EPISODE_TIMELINE).to_numpy()}
    for name in ("true", "played", "detected", "correct", "caught", "reward", "accuracy",
                 "similarity"):
        out[name] = _flatten(outcomes.column(name))[:, 0]
    if "novel" in outcomes.column_names:  # recorded since detectors flag "none of these"
        out["novel"] = _flatten(outcomes.column("novel"))[:, 0]
    out["belief"] = _flatten(outcomes.column("belief"))
    out["start"] = _flatten(outcomes.column("start")).reshape(-1, N_BODIES, 2)
    if batches["planning"]:
        planning = table("planning")
        if not np.array_equal(planning.column(EPISODE_TIMELINE).to_numpy(), out["episode"]):
            raise ValueError(f"{path}: the planning trajectories under {p!r} do not match its "
                             "episodes")
        out["predicted_prey"] = _flatten(planning.column("predicted")).reshape(
            planning.num_rows, -1, 2)
    return out
