"""Beliefs over the opponent types, kept as log-probabilities.

A belief beta is a probability distribution over the opponent policy library T (the four predator
policies). It lives in log space so that likelihoods far below the smallest float (a signal many
sigma away from every model) still rank the types instead of underflowing to 0 / 0 = NaN.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike


def uniform_log_belief(n: int) -> np.ndarray:
    """The uniform belief beta(tau) = 1 / n, the initial belief of Algorithm 2 (line 1).

    Args:
        n: number of types, >= 1.

    Returns:
        (n,) float64 array of log-probabilities, all -log(n).
    """
    if n < 1:
        raise ValueError(f"a belief needs at least one type, got n={n}")
    return np.full(n, -np.log(n), dtype=np.float64)


def _log_normalize(log_weights: np.ndarray) -> np.ndarray | None:
    """log_weights - logsumexp(log_weights), or None when every weight is 0 (all -inf)."""
    top = log_weights.max()
    if top == -np.inf:
        return None
    shifted = log_weights - top  # largest entry 0, so exp cannot overflow and the sum is >= 1
    return shifted - np.log(np.sum(np.exp(shifted)))


def _as_log_vector(values: ArrayLike, what: str) -> np.ndarray:
    out = np.asarray(values, dtype=np.float64)
    if not (out < np.inf).all():  # false exactly for NaN and +inf (np.isposinf is slow)
        raise ValueError(f"{what} must not contain NaN or +inf")
    return out


def update_log_belief(
    log_belief: ArrayLike,
    log_likelihoods: ArrayLike | Sequence[ArrayLike],
    floor: float,
) -> np.ndarray:
    """One episode's Bayesian belief update, in log space, followed by the belief floor.

    Equation (2) of the paper, with one signal sigma_k from playing pi_k:
        beta_k(tau) = P(sigma_k | tau, pi_k) beta_{k-1}(tau)
                      / sum_tau' P(sigma_k | tau', pi_k) beta_{k-1}(tau'),
    and equations (9) and (10), with two independent signals, the episodic reward u_k and either
    the reconstruction accuracy w_k or the planning similarity q_k:
        beta_k(tau) ∝ Omega(w_k | tau, pi_k, x_k) P(u_k | tau, pi_k) beta_{k-1}(tau),
        beta_k(tau) ∝ Theta(q_k | tau, pi_k, x_k) P(u_k | tau, pi_k) beta_{k-1}(tau).
    Here the product is log beta_{k-1} + sum of the log-likelihoods, normalised by log-sum-exp.

    Then the floor: beta <- max(beta, floor) / sum_tau max(beta, floor). This is the floor of the
    BPR literature (BPR+, Bayes-ToMoP) that keeps every type possible, so that the belief can
    follow the opponent when it switches policy; without it a type driven to 0 could never come
    back. Every entry of the result is at least floor / (1 + n floor).

    Never NaN, never a dead belief: when no type can explain the signals (every total log-weight
    -inf, e.g. all likelihoods -inf, or sums of values like -1e308 overflowing to -inf), the
    signals cannot tell the types apart and the (normalised) prior is kept; a prior with no mass
    at all is replaced by the uniform belief.

    Args:
        log_belief: (n,) log prior log beta_{k-1}; need not be normalised; -inf allowed.
        log_likelihoods: the signals' log-likelihoods under each type, (n,) for one signal or
            (m, n) / a sequence of m (n,) arrays for m signals; -inf allowed.
        floor: the belief floor, 0 <= floor <= 1 / n (0 for a plain Bayes update).

    Returns:
        (n,) float64 array, the log posterior, normalised: logsumexp is 0.

    Raises:
        ValueError: on NaN or +inf inputs, mismatched shapes or a bad floor.
    """
    prior = _as_log_vector(log_belief, "log_belief")
    if prior.ndim != 1 or prior.size == 0:
        raise ValueError(f"log_belief must be a non-empty 1-D array, got shape {prior.shape}")
    n = prior.size
    lik = _as_log_vector(log_likelihoods, "log_likelihoods")
    if lik.ndim == 1:
        lik = lik[np.newaxis]
    if lik.ndim != 2 or lik.shape[1] != n:
        raise ValueError(f"log_likelihoods must have shape ({n},) or (m, {n}), got {lik.shape}")
    if not (np.isfinite(floor) and floor >= 0.0 and n * floor <= 1.0 + 1e-12):
        raise ValueError(f"floor must lie in [0, 1/n] = [0, {1.0 / n}], got {floor}")

    log_prior = _log_normalize(prior)
    if log_prior is None:
        log_prior = uniform_log_belief(n)
    with np.errstate(over="ignore"):  # -1e308 + -1e308 -> -inf is the intended saturation
        total = log_prior + np.sum(lik, axis=0)
    posterior = _log_normalize(total)
    if posterior is None:
        posterior = log_prior
    if floor > 0.0:
        posterior = _log_normalize(np.maximum(posterior, np.log(floor)))
    return posterior


def belief_probs(log_belief: ArrayLike) -> np.ndarray:
    """The probabilities beta(tau) of a log belief, normalised to sum to 1.

    Args:
        log_belief: (n,) log-probabilities, possibly unnormalised; at least one entry > -inf.

    Returns:
        (n,) float64 array of probabilities summing to 1.

    Raises:
        ValueError: on NaN or +inf entries, or when every entry is -inf.
    """
    log_b = _as_log_vector(log_belief, "log_belief")
    normalised = _log_normalize(log_b) if log_b.size else None
    if normalised is None:
        raise ValueError("a belief with no mass has no probabilities")
    probs = np.exp(normalised)
    return probs / np.sum(probs)
