"""What a detector may learn from an episode or a step it played.

Each optional signal is one field, named as a detector lists it in its `needs`
(`SIGNALS`); the runner computes it only for the detectors that need it, and leaves it None
(NaN for a number) for the others.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MoveEvidence:
    """The predator moves the prey saw, scored in the synced planning world
    (`detection.planning`) under every type and under "none of these"."""

    log_likelihood: np.ndarray
    """(n_tau,) log-likelihood of the seen moves under every type (0 with none seen)."""
    none_log_likelihood: float
    """The same under "none of these" (`planning.none_of_these`; the novelty test's
    alternative); NaN where none is given."""
    seen: int | None = None
    """How many predator moves the prey saw in the episode (None in a step's signals)."""


@dataclass(frozen=True)
class EpisodeSignals:
    """What a detector may learn from one episode it played."""

    policy: int
    """The response policy played."""
    reward: float
    """u: the prey's episodic reward."""
    caught: bool
    """Whether any predator touched the prey in the episode (a loss, for Bayes-ToMoP)."""
    accuracy: float = math.nan
    """w: fraction of the predators' actions that x_policy reconstructed (needs their actions)."""
    library_accuracy: np.ndarray | None = None
    """(n_x,) w of every opponent model x of the library on this episode."""
    similarity: float = math.nan
    """q: mean squared error between the prey's observations in the parallel planning world and
    in the real one."""
    sightings: np.ndarray | None = None
    """(n_tau,) tempered log rho_tau of the predator moves the prey saw (Deep BPR+)."""
    moves: MoveEvidence | None = None
    """The seen predator moves under every type's move model (`detection.move_networks`)."""
    ideal: MoveEvidence | None = None
    """The same under every type's true scripted policy (references only)."""


@dataclass(frozen=True)
class StepSignals:
    """What a step-level detector may learn from one step it played (`StepDetector`)."""

    step: int
    """t: the step within the episode, from 0."""
    policy: int
    """The response policy that acted at this step."""
    reward: float
    """The prey's reward at this step."""
    moves: MoveEvidence | None = None
    """This step's seen predator moves under every type's move model (`EpisodeSignals.moves`
    sums them over the episode)."""
    ideal: MoveEvidence | None = None
    """The same under every type's scripted policy (references only)."""
    sightings: np.ndarray | None = None
    """(M, n_tau) log rho_tau(a | o) of this step's M sightings (Deep BPR+'s models)."""


SIGNALS = ("accuracy", "library_accuracy", "similarity", "sightings", "moves", "ideal")
"""What a detector may list in `needs`: the optional fields of `EpisodeSignals` (and, of
them, `StepSignals`'s `sightings`, `moves` and `ideal`). Policy, reward and caught are always
given; only a reference may need `ideal`."""

STEP_SIGNALS = ("sightings", "moves", "ideal")
"""The signals a step's `StepSignals` may carry."""
