"""Novelty: saying "none of these" when no library type explains the recent evidence.

Page's CUSUM (Page, 1954) of the log-likelihood ratio of an alternative model, "none of these",
against every type tau of the library, one statistic per type, kept within [0, 2h]:
    S_tau <- min(2h, max(0, S_tau + log p(y | none) - log p(y | tau))),
after each piece of evidence y (a step's seen moves, or an episode's); the flag is
    min_tau S_tau > h,
i.e. every type has been beaten by the alternative by more than h nats over some recent stretch
of evidence (BPR+'s test, "every model explains the recent episodes poorly", as a sequential
likelihood-ratio test). The statistic of the type that plays drifts down and stays near 0, so
a switch between known types raises no flag; the ceiling 2h, like a belief floor, bounds how
long a library type returning after a novel stretch takes to clear the flag (h nats of its
evidence).

For the synced planning world's move signals the alternative is `detection.planning.
none_of_these`, scored on the same predictions (`detection.planning.scored_under`). The
episode-level tests also read whether the prey saw any predator move at all
(`saw_any_log_likelihoods`): the library's types hunt the prey and are seen in most episodes,
an opponent that lies in wait may not be.
"""

from __future__ import annotations

import math

import numpy as np


def cusum_update(statistic: np.ndarray, log_none: float | np.ndarray, log_types: np.ndarray,
                 threshold: float) -> np.ndarray:
    """(..., n_tau) min(2h, max(0, S + log p(y | none) - log p(y | tau))) for every type, with
    h = `threshold`; rows of statistics take (..., 1) `log_none`."""
    s = statistic + log_none - np.asarray(log_types, dtype=np.float64)
    return np.clip(s, 0.0, 2.0 * threshold)


def novelty_flag(statistic: np.ndarray, threshold: float) -> np.ndarray:
    """(...) whether every type's statistic (..., n_tau) exceeds `threshold` nats: "none of
    these"."""
    return np.min(statistic, axis=-1) > threshold


def saw_any_log_likelihoods(unseen: np.ndarray, saw_none: bool) -> tuple[np.ndarray, float]:
    """log P(s | tau, pi) for every type and log P(s | none) of s, whether the prey saw no
    predator move in an episode (`saw_none`), from the (n_tau,) offline rates
    p_tau = P(no move seen | tau, pi) of the policy played (`OfflineModels.unseen_probability`):
        P(no move seen | none) = 1/2 * 1/2 + 1/2 * mean_tau p_tau,
    by halves a fair coin and any library type's rate, as `detection.planning.none_of_these`
    mixes any move at all with the types' moves.
    """
    p = np.asarray(unseen, dtype=np.float64)
    none = 0.25 + 0.5 * float(p.mean())
    if saw_none:
        return np.log(p), math.log(none)
    return np.log1p(-p), math.log1p(-none)
