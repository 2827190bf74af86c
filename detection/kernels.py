"""How the runner asks many detectors at once.

The runner plays every (detector, run) world side by side and asks the detectors of one class
and one `models` together (`DetectorBatch`). A built-in class has a batch kernel (`KERNELS`)
that does the work of all its instances on rows, each row with the bits of that instance's
plain method; any other class, a subclass of a built-in one included, is asked one by one
(`Kernel`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from detection.belief import belief_probs_rows, summed_log_likelihoods, update_log_beliefs
from detection.detectors import (
    BELIEF_FLOOR,
    BayesLab,
    BayesLabA,
    BayesLabAAll,
    BayesLabSync,
    BayesLabSyncStep,
    BayesOKR,
    BPRPlus,
    DeepBPRPlus,
    Detector,
    IdealObserver,
    IdealObserverStep,
    StepDetector,
)
from detection.novelty import novelty_flag
from detection.selection import bpr_pi_choices
from detection.signals import STEP_SIGNALS, EpisodeSignals, MoveEvidence, StepSignals
from detection.state_rows import rows_of
from detection.step_beliefs import cached_bpr_ei, enqueue, okr_step, step_log_beliefs


@dataclass(frozen=True)
class StepColumns:
    """One step's signals of N step-level detectors as columns: detector i played `policies[i]`
    and earned `rewards[i]` in world `world[i]`, one of F worlds whose signals are rows of
    `values` (`detection.step_play`): "moves" and "ideal" (F, n_tau), "moves_none" and
    "ideal_none" (F,), and "sightings" (S, n_tau), world f's rows
    `sightings_at[f]:sightings_at[f + 1]`. `given[signal]` (F,) says which worlds have
    "moves", "ideal" (with their "_none") and "sightings". The
    kernels read the columns; a detector asked by its own methods gets its `StepSignals`."""

    step: int
    policies: np.ndarray
    rewards: np.ndarray
    values: dict[str, np.ndarray]
    given: dict[str, np.ndarray]
    world: np.ndarray
    sightings_at: np.ndarray | None = None

    @classmethod
    def of(cls, signals: Sequence[StepSignals]) -> StepColumns:
        """The columns of N detectors' own `StepSignals` (of one step), each its own world."""
        values: dict[str, np.ndarray] = {}
        given: dict[str, np.ndarray] = {}
        for s in ("moves", "ideal"):
            evidence = [getattr(x, s) for x in signals]
            given[s] = np.array([e is not None for e in evidence])
            if given[s].any():
                width = next(len(e.log_likelihood) for e in evidence if e is not None)
                values[s] = np.array([np.full(width, np.nan) if e is None else e.log_likelihood
                                      for e in evidence], dtype=np.float64)
                values[f"{s}_none"] = np.array([np.nan if e is None else e.none_log_likelihood
                                                for e in evidence], dtype=np.float64)
        sightings = [x.sightings for x in signals]
        given["sightings"] = np.array([x is not None for x in sightings])
        at = None
        if given["sightings"].any():
            width = next(np.shape(x)[1] for x in sightings if x is not None)
            present = [np.zeros((0, width)) if x is None else np.asarray(x, dtype=np.float64)
                       for x in sightings]
            values["sightings"] = np.concatenate(present)
            at = np.cumsum([0] + [len(x) for x in present])
        return cls(signals[0].step, np.array([x.policy for x in signals]),
                   np.array([x.reward for x in signals]), values, given,
                   np.arange(len(signals)), at)

    def rows(self, rows: Sequence[int]) -> StepColumns:
        """The columns of the detectors `rows`."""
        return StepColumns(self.step, self.policies[rows], self.rewards[rows], self.values,
                           self.given, self.world[rows], self.sightings_at)

    def has(self, signal: str) -> bool:
        """Whether every detector's world has `signal`."""
        return bool(self.given[signal][self.world].all())

    def column(self, signal: str) -> np.ndarray:
        """Every detector's value of "moves", "ideal" or their "_none" (`has` it)."""
        return self.values[signal][self.world]

    def sightings(self, i: int) -> np.ndarray:
        """(M, n_tau) detector i's sightings (`has` them)."""
        w = int(self.world[i])
        return self.values["sightings"][self.sightings_at[w]:self.sightings_at[w + 1]]

    def sighting_counts(self) -> np.ndarray:
        """(N,) how many sightings each detector's world has (`has` them)."""
        return np.diff(self.sightings_at)[self.world]

    def signals(self, i: int, needs: frozenset[str]) -> StepSignals:
        """Detector i's `StepSignals`: only the signals it `needs`."""
        given: dict[str, object] = {}
        w = int(self.world[i])
        for signal in needs & set(STEP_SIGNALS):
            if not self.given[signal][w]:
                continue
            given[signal] = (self.sightings(i) if signal == "sightings" else MoveEvidence(
                self.values[signal][w], float(self.values[f"{signal}_none"][w])))
        return StepSignals(self.step, int(self.policies[i]), float(self.rewards[i]), **given)


class Kernel:
    """The plain methods of every detector of a group, one by one."""

    def choose(self, detectors: Sequence[Detector]) -> list[int]:
        return [d.choose() for d in detectors]

    def update(self, detectors: Sequence[Detector], signals: Sequence[EpisodeSignals]) -> None:
        for detector, episode in zip(detectors, signals, strict=True):
            detector.update(episode)

    def beliefs(self, detectors: Sequence[Detector]) -> np.ndarray:
        return np.array([d.belief() for d in detectors])

    def novel(self, detectors: Sequence[Detector]) -> np.ndarray:
        return np.array([d.novel() for d in detectors], dtype=bool)

    def choose_step(self, detectors: Sequence[StepDetector]) -> list[int]:
        return [d.choose_step() for d in detectors]

    def update_step(self, detectors: Sequence[StepDetector], columns: StepColumns) -> None:
        for i, detector in enumerate(detectors):
            detector.update_step(columns.signals(i, detector.needs))


class _BPRKernel(Kernel):
    """The BPR family's episode forms on rows (`bpr_pi_choices`, `update_log_beliefs`,
    `belief_probs_rows`)."""

    def choose(self, detectors: Sequence[Detector]) -> list[int]:
        models = detectors[0].models
        p = models.performance
        return bpr_pi_choices(self.beliefs(detectors), p.mean, p.std, models.u_max).tolist()

    def update(self, detectors: Sequence[Detector], signals: Sequence[EpisodeSignals]) -> None:
        for detector, episode in zip(detectors, signals, strict=True):
            detector.before_update(episode)
        evidence = np.array([summed_log_likelihoods(d.log_likelihoods(episode), d.n_types)
                             for d, episode in zip(detectors, signals, strict=True)])
        posterior = update_log_beliefs(np.array([d.log_belief for d in detectors]), evidence,
                                       BELIEF_FLOOR)
        for detector, log_belief, episode in zip(detectors, posterior, signals, strict=True):
            detector.log_belief = log_belief
            detector.after_update(episode)

    def beliefs(self, detectors: Sequence[Detector]) -> np.ndarray:
        return belief_probs_rows(np.array([d.log_belief for d in detectors]))


class _MoveNoveltyKernel(_BPRKernel):
    """`_BPRKernel` with the move-based novelty flags on rows."""

    def novel(self, detectors: Sequence[Detector]) -> np.ndarray:
        return novelty_flag(np.array([d.cusum for d in detectors]), detectors[0].novelty_nats)


class _StepKernel(Kernel):
    """A kernel of step forms whose `choose` is their `choose_step` (`_StepBPR`, `BayesOKR`)."""

    def choose(self, detectors: Sequence[Detector]) -> list[int]:
        return self.choose_step(detectors)


class _StepBPRKernel(_StepKernel):
    """The step forms of the BPR family on rows (`detection.step_beliefs`), of their state's
    shared rows (`detection.state_rows`)."""

    def choose_step(self, detectors: Sequence[StepDetector]) -> list[int]:
        state = rows_of(detectors)
        return cached_bpr_ei(state["log_belief"], state["cached"], state["choice"],
                             detectors[0].models, from_log=True).tolist()

    def update_step(self, detectors: Sequence[StepDetector], columns: StepColumns) -> None:
        first, state = detectors[0], rows_of(detectors)
        if not columns.has(first.move_signal):
            raise ValueError(f"{first.name} needs the step's {first.move_signal!r} signal")
        state["log_belief"], state["cusum"] = step_log_beliefs(
            state["log_belief"], state["cusum"], columns.column(first.move_signal),
            columns.column(f"{first.move_signal}_none"), first.step_floor, first.novelty_nats)

    def beliefs(self, detectors: Sequence[Detector]) -> np.ndarray:
        return belief_probs_rows(rows_of(detectors)["log_belief"])

    def novel(self, detectors: Sequence[Detector]) -> np.ndarray:
        return novelty_flag(rows_of(detectors)["cusum"], detectors[0].novelty_nats)


class _OKRKernel(_StepKernel):
    """Bayes-OKR's steps on rows (`detection.step_beliefs.okr_step`), of its state's shared
    rows (`detection.state_rows`)."""

    def choose_step(self, detectors: Sequence[StepDetector]) -> list[int]:
        state = rows_of(detectors)
        return cached_bpr_ei(state["zeta"], state["cached"], state["choice"],
                             detectors[0].models).tolist()

    def update_step(self, detectors: Sequence[StepDetector], columns: StepColumns) -> None:
        if not columns.has("sightings"):
            raise ValueError("bayes-okr needs the sightings' log-probabilities")
        state = rows_of(detectors)
        counts = columns.sighting_counts()
        owner = np.repeat(np.arange(len(detectors)), counts)
        first = columns.sightings_at[columns.world]  # each detector's first sighting
        ends = np.cumsum(counts)
        taken = np.arange(ends[-1] if len(ends) else 0) - np.repeat(ends - counts, counts)
        state["queue"], state["queued"] = enqueue(
            state["queue"], state["queued"],
            columns.values["sightings"][np.repeat(first, counts) + taken], owner)
        state["t"] = state["t"] + 1
        state["xi"], state["zeta"] = okr_step(state["queue"], counts > 0, state["xi"],
                                              state["beta"], state["t"], BayesOKR)

    def beliefs(self, detectors: Sequence[Detector]) -> np.ndarray:
        return rows_of(detectors)["zeta"].copy()  # `BayesOKR.belief`

    def novel(self, detectors: Sequence[Detector]) -> np.ndarray:
        return np.zeros(len(detectors), dtype=bool)  # it never flags


_PLAIN = Kernel()
KERNELS: dict[type[Detector], Kernel] = {
    **dict.fromkeys((BayesLab, BayesLabA, BayesLabAAll, BPRPlus, DeepBPRPlus), _BPRKernel()),
    **dict.fromkeys((BayesLabSync, IdealObserver), _MoveNoveltyKernel()),
    **dict.fromkeys((BayesLabSyncStep, IdealObserverStep), _StepBPRKernel()),
    BayesOKR: _OKRKernel(),
}
"""The batch kernel of each built-in class, by its exact type: a subclass, which may override
any method, is asked one by one."""


def checked_policy(detector: Detector, policy: object) -> int:
    """`policy` as chosen by `detector`, or a one-line ValueError naming it when it is not one
    of the library's policies 0..n_types-1 (it would play another run's episode)."""
    if isinstance(policy, bool) or not isinstance(policy, int | np.integer) \
            or not 0 <= policy < detector.n_types:
        raise ValueError(f"detector {detector.name!r} chose policy {policy!r}; a policy is an "
                         f"index 0..{detector.n_types - 1}")
    return int(policy)


class DetectorBatch:
    """N detectors asked together: grouped by class and offline models, in order of first
    appearance, each group through its kernel (`KERNELS`); every answer comes back in the
    detectors' order."""

    def __init__(self, detectors: Sequence[Detector]) -> None:
        self.detectors = list(detectors)
        by_key: dict[tuple[type, int], list[int]] = {}
        for w, d in enumerate(self.detectors):
            by_key.setdefault((type(d), id(d.models)), []).append(w)
        self._groups = [(KERNELS.get(cls, _PLAIN), rows, [self.detectors[w] for w in rows])
                        for (cls, _), rows in by_key.items()]

    def __len__(self) -> int:
        return len(self.detectors)

    def choices(self, *, per_step: bool = False) -> np.ndarray:
        """(N,) every detector's `choose` (`choose_step` with `per_step`), each checked
        (`checked_policy`)."""
        out = np.empty(len(self), dtype=np.int64)
        for kernel, rows, group in self._groups:
            chosen = kernel.choose_step(group) if per_step else kernel.choose(group)
            # A built-in kernel chooses on BPR-EI's rows: only a detector's own methods are
            # checked.
            out[rows] = chosen if kernel is not _PLAIN else [
                checked_policy(d, c) for d, c in zip(group, chosen, strict=True)]
        return out

    def update(self, signals: Sequence[EpisodeSignals]) -> None:
        """Every detector's `update` with its episode's signals."""
        for kernel, rows, group in self._groups:
            kernel.update(group, [signals[w] for w in rows])

    def update_step(self, columns: StepColumns) -> None:
        """Every (step-level) detector's `update_step` with its step's signals."""
        for kernel, rows, group in self._groups:
            kernel.update_step(group, columns.rows(rows))

    def beliefs(self) -> np.ndarray:
        """(N, n_tau) every detector's `belief`."""
        return self._answers("beliefs")

    def novel(self) -> np.ndarray:
        """(N,) every detector's `novel` flag."""
        return self._answers("novel")

    def _answers(self, question: str) -> np.ndarray:
        answers = [(rows, getattr(kernel, question)(group))
                   for kernel, rows, group in self._groups]
        if not answers:
            return np.zeros(0)
        first = answers[0][1]
        out = np.empty((len(self), *first.shape[1:]), dtype=first.dtype)
        for rows, values in answers:
            out[rows] = values
        return out
