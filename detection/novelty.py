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

For the synced planning world's move signals the alternative is a team whose every move is
equally likely (1/5), scored on the same predictions (`detection.planning.scored_moves`).
"""

from __future__ import annotations

import numpy as np


def cusum_update(statistic: np.ndarray, log_none: float, log_types: np.ndarray,
                 threshold: float) -> np.ndarray:
    """(n_tau,) min(2h, max(0, S + log p(y | none) - log p(y | tau))) for every type, with
    h = `threshold`."""
    s = statistic + log_none - np.asarray(log_types, dtype=np.float64)
    return np.clip(s, 0.0, 2.0 * threshold)


def novelty_flag(statistic: np.ndarray, threshold: float) -> bool:
    """Whether every type's statistic exceeds `threshold` nats: "none of these"."""
    return bool(np.min(statistic) > threshold)
