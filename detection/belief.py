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


def _log_normalize(log_weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(log_weights - logsumexp(log_weights) along the last axis, which rows have any weight):
    a row whose every weight is 0 (all -inf) comes back as it was."""
    top = log_weights.max(axis=-1, keepdims=True)
    alive = top[..., 0] != -np.inf
    shifted = log_weights - np.where(alive[..., None], top, 0.0)  # largest entry 0: no overflow
    with np.errstate(divide="ignore", invalid="ignore"):  # the dead rows, put back below
        normalised = shifted - np.log(np.sum(np.exp(shifted), axis=-1, keepdims=True))
    return np.where(alive[..., None], normalised, log_weights), alive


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
    total = summed_log_likelihoods(log_likelihoods, prior.size)
    return update_log_beliefs(prior[np.newaxis], total[np.newaxis], floor)[0]


def summed_log_likelihoods(log_likelihoods: ArrayLike | Sequence[ArrayLike], n: int) -> np.ndarray:
    """(n,) the sum of m signals' log-likelihoods under each of n types, given as (n,), (m, n)
    or a sequence of m (n,) arrays (what `update_log_belief` adds to the prior)."""
    lik = _as_log_vector(log_likelihoods, "log_likelihoods")
    if lik.ndim == 1:
        lik = lik[np.newaxis]
    if lik.ndim != 2 or lik.shape[1] != n:
        raise ValueError(f"log_likelihoods must have shape ({n},) or (m, {n}), got {lik.shape}")
    with np.errstate(over="ignore"):  # -1e308 + -1e308 -> -inf is the intended saturation
        return np.sum(lik, axis=0)


def update_log_beliefs(log_beliefs: ArrayLike, log_likelihoods: ArrayLike,
                       floor: float) -> np.ndarray:
    """`update_log_belief` of N beliefs at once, each row with its own (summed) signals; every
    row gets the bits it would get alone, whatever the other rows.

    Args:
        log_beliefs: (N, n) log priors, as `update_log_belief`'s.
        log_likelihoods: (N, n) each row's log-likelihood of its signals under each type.
        floor: the belief floor, 0 <= floor <= 1 / n.

    Returns:
        (N, n) float64 log posteriors, normalised.
    """
    prior = _as_log_vector(log_beliefs, "log_beliefs")
    lik = _as_log_vector(log_likelihoods, "log_likelihoods")
    if prior.ndim != 2 or prior.shape[1] == 0 or lik.shape != prior.shape:
        raise ValueError(f"log_beliefs and log_likelihoods must both have one shape (N, n), "
                         f"got {prior.shape} and {lik.shape}")
    n = prior.shape[1]
    if not (np.isfinite(floor) and floor >= 0.0 and n * floor <= 1.0 + 1e-12):
        raise ValueError(f"floor must lie in [0, 1/n] = [0, {1.0 / n}], got {floor}")
    log_prior, alive = _log_normalize(prior)
    log_prior = np.where(alive[:, np.newaxis], log_prior, uniform_log_belief(n))
    with np.errstate(over="ignore"):  # -1e308 + -1e308 -> -inf is the intended saturation
        total = log_prior + lik
    posterior, alive = _log_normalize(total)
    posterior = np.where(alive[:, np.newaxis], posterior, log_prior)
    if floor > 0.0:
        posterior = _log_normalize(np.maximum(posterior, np.log(floor)))[0]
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
    if not log_b.size:
        raise ValueError("a belief with no mass has no probabilities")
    return belief_probs_rows(log_b[np.newaxis])[0]


def belief_probs_rows(log_beliefs: np.ndarray) -> np.ndarray:
    """`belief_probs` of every row of (N, n) log beliefs (float64, none NaN or +inf), each
    with the bits it would get alone."""
    normalised, alive = _log_normalize(log_beliefs)
    if not alive.all():
        raise ValueError("a belief with no mass has no probabilities")
    probs = np.exp(normalised)
    return probs / np.sum(probs, axis=-1, keepdims=True)
