"""Record a sample of training episodes (`bayeslab train --record FILE.rrd`).

A `learning.train.Observer`: for every `every`-th batch of each pair it keeps world 0's episode
and writes it under `train/<opponent>` (the `episode` timeline counts the recorded episodes, the
entity's `batch` scalar says which batch each came from).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from learning.train import Observer, StepRecord
from sim.config import DEFAULT_CONFIG, WorldConfig
from viz.recording import Episode, Recorder


class TrainingRecorder(Observer):
    """Keeps world 0's episode of every `every`-th batch and writes it to a `.rrd` file.

    Args:
        path: the recording to write (atomically, on `close`).
        every: record one episode per this many batches of each pair.
        config: the world's constants.
    """

    def __init__(self, path: str | os.PathLike[str], *, every: int = 50,
                 config: WorldConfig = DEFAULT_CONFIG) -> None:
        if every < 1:
            raise ValueError(f"--record-every must be at least 1, got {every}")
        self.every = every
        self.steps = config.episode_steps
        self._recorder = Recorder(path, prefix="train", config=config)
        self._rows: list[StepRecord] = []

    def on_step(self, step: StepRecord) -> None:
        if step.batch % self.every:
            return
        self._rows.append(step)
        if step.t == self.steps - 1:
            self._write(self._rows)
            self._rows = []

    def _write(self, rows: list[StepRecord]) -> None:
        episode = Episode(
            positions=np.stack([r.positions[0] for r in rows]),
            radii=self._recorder.radii,
            vision=np.stack([r.vision[0] for r in rows]),
            prey_actions=np.array([r.actions[0] for r in rows], dtype=np.int64),
            predator_actions=np.stack([r.predator_actions[0] for r in rows]).astype(np.int64),
            rewards=np.array([r.rewards[0] for r in rows], dtype=np.float64),
            collisions=np.stack([r.collisions[0] for r in rows]),
            opponent=rows[0].opponent,
        )
        prefix = f"train/{rows[0].opponent}"
        index = self._recorder.write_episode(episode, prefix=prefix)
        self._recorder.send_columns(
            f"{prefix}/batch", [rr.TimeColumn("episode", sequence=[index])],
            rr.Scalars.columns(scalars=[float(rows[0].batch)]))

    def send_provenance(self, provenance: dict[str, Any]) -> None:
        """Store where the recording came from as its property (`Recorder.send_provenance`)."""
        self._recorder.send_provenance(provenance)

    def close(self) -> Path:
        """Finish the file and move it into place; returns its path."""
        return self._recorder.close()

    def abort(self) -> None:
        """Drop the temporary file (after a failed run)."""
        self._recorder.abort()
