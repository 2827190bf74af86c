"""The step-level beliefs, on rows: every function takes the state of N detectors stacked
(N, n_tau) and gives each row the bits it gets alone, so one detector's plain method and the
runner's batch kernel (`detection.kernels`) share them."""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from detection.belief import belief_probs, belief_probs_rows, update_log_beliefs
from detection.novelty import cusum_update
from detection.selection import bpr_pi_choices
from detection.signal_models import OfflineModels


def cached_bpr_ei(states: np.ndarray, cached: np.ndarray, choices: np.ndarray,
                  models: OfflineModels, *, from_log: bool = False) -> np.ndarray:
    """(N,) BPR-EI's choice for each row of `states` (N, n_tau): beliefs, or log beliefs with
    `from_log`. A row whose state has the bits of the state its last choice was made on
    (`cached`, with `choices`; -1: none yet) keeps that choice: most steps leave a belief as it
    was, and the integral is the costliest thing a step does. The others are chosen together
    (`bpr_pi_choices`, each row with the bits `bpr_pi` gives it alone), and `cached` and
    `choices` take their states and choices."""
    states = np.ascontiguousarray(states, dtype=np.float64)
    asked = np.flatnonzero((cached.view(np.uint64) != states.view(np.uint64)).any(axis=1)
                           | (choices < 0))
    if len(asked):
        beliefs = belief_probs_rows(states[asked]) if from_log else states[asked]
        p = models.performance
        choices[asked] = bpr_pi_choices(beliefs, p.mean, p.std, models.u_max)
        cached[asked] = states[asked]
    return choices.copy()


def step_log_beliefs(log_beliefs: np.ndarray, cusums: np.ndarray, evidence: np.ndarray,
                     log_none: np.ndarray, floor: float,
                     nats: float) -> tuple[np.ndarray, np.ndarray]:
    """One step of the step forms' belief and novelty test on N rows:
        log beta(tau) <- log beta(tau) + l(tau), normalised, floored (`update_log_beliefs`),
        S(tau) <- min(2h, max(0, S(tau) + l_none - l(tau)))   (`cusum_update`),
    with l the step's (N, n_tau) `evidence`; a row that saw no move (l = 0) is left as it is,
    and a row without an alternative (`log_none` NaN) keeps its statistic."""
    log_beliefs, cusums = log_beliefs.copy(), cusums.copy()
    rows = np.flatnonzero((evidence != 0.0).any(axis=1))
    if not len(rows):
        return log_beliefs, cusums
    log_beliefs[rows] = update_log_beliefs(log_beliefs[rows], evidence[rows], floor)
    tested = rows[~np.isnan(log_none[rows])]
    if len(tested):
        cusums[tested] = cusum_update(cusums[tested], log_none[tested, np.newaxis],
                                      evidence[tested], nats)
    return log_beliefs, cusums


class OKRConstants(Protocol):
    """Bayes-OKR's constants (`detection.detectors.BayesOKR`)."""

    rho: float
    eps: float
    floor: float


def start_okr_episode(log_belief: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(beta, xi, zeta, t) at an episode's start: all three the belief, t = 0."""
    beta = belief_probs(log_belief)
    return beta, beta.copy(), beta.copy(), 0


def _normalise_rows(weights: np.ndarray, c: OKRConstants) -> np.ndarray:
    """(N, n_tau) rows of weights -> probabilities: eps added, floored, renormalised."""
    n = weights.shape[1]
    p = (weights + c.eps) / (weights.sum(axis=1, keepdims=True) + n * c.eps)
    p = np.maximum(p, c.floor)
    return p / p.sum(axis=1, keepdims=True)


def enqueue(queues: np.ndarray, counts: np.ndarray, moves: np.ndarray,
            owner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bayes-OKR's queues Q, (G, length, n_tau) holding counts (G,) moves each (oldest first,
    zeros after), once the moves (S, n_tau) have entered them in order, move s into queue
    owner[s] (sorted): each keeps its last `length` moves."""
    groups, length, _ = queues.shape
    added = np.bincount(owner, minlength=groups)
    total = counts + added
    combined = np.concatenate([queues, np.zeros((groups, added.max(initial=0),
                                                 queues.shape[2]))], axis=1)
    rank = np.arange(len(owner)) - np.searchsorted(owner, owner)  # its place among its queue's
    combined[owner, counts[owner] + rank] = moves
    at = np.maximum(total - length, 0)[:, None] + np.arange(length)  # the last `length`
    out = np.take_along_axis(combined, np.minimum(at, combined.shape[1] - 1)[:, :, None], axis=1)
    out[at >= total[:, None]] = 0.0
    return out, np.minimum(total, length)


def okr_step(queues: np.ndarray, added: np.ndarray, xi: np.ndarray, beta: np.ndarray,
             t: np.ndarray, c: OKRConstants) -> tuple[np.ndarray, np.ndarray]:
    """(xi, zeta) of N rows after a step of Bayes-OKR: the rows that `added` a move to their
    queue (`queues` (N, c.queue, n_tau), each its last moves' log rho_tau, oldest first, zeros
    after) take
        P(Q | tau) = (prod_Q rho_tau + eps) / (sum_tau' prod_Q rho_tau' + n eps),
        xi(tau) <- normalised P(Q | tau) xi(tau);
    then every row zeta = rho^t beta + (1 - rho^t) xi and xi <- zeta (t: each row's step, from
    1)."""
    xi = xi.copy()
    seen = np.flatnonzero(added)
    if len(seen):
        n = xi.shape[1]
        stacked = queues[seen]
        # The queue's sum runs down its moves in order (zeros after the last add nothing).
        with np.errstate(over="ignore"):  # -1e308 + -1e308 -> -inf: a zero product
            total = stacked.sum(axis=1)
        # prod_Q rho_tau divided by its largest entry, so that it cannot underflow; eps is
        # divided by the same (capped where that overflows: still far above every weight,
        # so P(Q | tau) is as uniform as uncapped); exp(-top) is math.exp's.
        top = total.max(axis=1)
        finite = np.isfinite(top)
        q = np.full(total.shape, 1.0 / n)  # every product 0: P(Q | tau) = eps / (n eps)
        weights = np.exp(total[finite] - top[finite, None])
        eps = np.array([c.eps * math.exp(min(700.0, -x)) for x in top[finite].tolist()])
        q[finite] = ((weights + eps[:, None])
                     / (weights.sum(axis=1, keepdims=True) + n * eps[:, None]))
        xi[seen] = _normalise_rows(q * xi[seen], c)
    r = np.array([c.rho ** step for step in np.asarray(t).tolist()])[:, None]
    zeta = r * beta + (1.0 - r) * xi
    return zeta.copy(), zeta
