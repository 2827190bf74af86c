"""Choosing the response policy from a belief: BPR-EI (equation (8)) and a true EI variant.

Both rules score every policy pi of the library against the performance models
P(U | tau, pi) = N(mu[tau, pi], sigma[tau, pi]**2), given as (n_tau, n_pi) arrays of means and
stds, and pick the best score, ties going to the lowest index. The improvement threshold is the
optimal estimated utility under the belief,
    U_bar = max_pi sum_tau beta(tau) mu[tau, pi],
and U_max is the largest utility the task allows (math.inf when there is none).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from detection.gaussian import MIN_STD, normal_sf

_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


def _check(
    belief: ArrayLike, means: ArrayLike, stds: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated float64 (belief normalised, means, stds floored at MIN_STD); the belief may be
    (n_tau,) or rows (N, n_tau), each normalised on its own."""
    beta = np.asarray(belief, dtype=np.float64)
    mu = np.asarray(means, dtype=np.float64)
    sigma = np.asarray(stds, dtype=np.float64)
    if mu.ndim != 2 or mu.size == 0:
        raise ValueError(f"means must be a non-empty (n_tau, n_pi) array, got shape {mu.shape}")
    if sigma.shape != mu.shape:
        raise ValueError(f"stds must have the shape of means {mu.shape}, got {sigma.shape}")
    if beta.ndim not in (1, 2) or beta.shape[-1] != mu.shape[0]:
        raise ValueError(f"belief must have shape ({mu.shape[0]},), got {beta.shape}")
    if not (np.isfinite(mu).all() and np.isfinite(sigma).all()):
        raise ValueError("means and stds must be finite")
    total = np.sum(beta, axis=-1, keepdims=True)
    if not np.isfinite(beta).all() or (beta < 0).any() or (total <= 0).any():
        raise ValueError("belief must be finite, >= 0 and not all zero")
    return beta / total, mu, np.maximum(sigma, MIN_STD)


def optimal_estimated_utility(belief: ArrayLike, means: ArrayLike) -> float:
    """U_bar = max_pi sum_tau beta(tau) E[U | tau, pi], the threshold of equation (8).

    Args:
        belief: (n_tau,) probabilities beta(tau).
        means: (n_tau, n_pi) means mu[tau, pi] of the performance models.

    Returns:
        U_bar.
    """
    beta, mu, _ = _check(belief, means, np.ones_like(np.asarray(means, dtype=np.float64)))
    return float(np.max(beta @ mu))


_TAILS: dict[tuple[tuple[int, ...], bytes], tuple[np.ndarray, ...]] = {}
"""`_upper_end`'s answers by hi's shape and bits (hi is fixed by the performance models and
U_max, so a run asks about a few hi only)."""


def _upper_end(hi: np.ndarray) -> tuple[np.ndarray, ...]:
    """(sf(hi), 1 - sf(hi), sf(-hi), hi <= 0) of the standardised upper end, remembered."""
    key = (hi.shape, hi.tobytes())
    if (tails := _TAILS.get(key)) is None:
        if len(_TAILS) >= 64:  # a bound, not an LRU: more than a few distinct hi is unusual
            _TAILS.clear()
        sf_hi = normal_sf(hi)
        tails = _TAILS[key] = (sf_hi, 1.0 - sf_hi, normal_sf(-hi), hi <= 0)
    return tails


def _normal_mass(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Phi(hi) - Phi(lo) for lo <= hi, from whichever tail keeps its precision:
        sf(lo) - sf(hi)        if lo >= 0 (both in the upper tail),
        sf(-hi) - sf(-lo)      if hi <= 0 (both in the lower tail),
        1 - sf(hi) - sf(-lo)   otherwise,
    clipped to [0, 1]. Each pair needs one erfc of lo (sf(lo) or sf(-lo)); those of hi are
    remembered (`_upper_end`)."""
    sf_hi, below_sf_hi, sf_minus_hi, hi_negative = _upper_end(hi)
    upper = lo >= 0
    tail = normal_sf(np.where(upper, lo, -lo))  # sf(lo) where lo >= 0, else sf(-lo)
    mass = np.where(upper, tail - sf_hi,
                    np.where(hi_negative, sf_minus_hi - tail, below_sf_hi - tail))
    return np.clip(mass, 0.0, 1.0)


def _std_normal_pdf(z: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):  # z**2 -> inf gives exp(-inf) = 0, the right limit
        return _INV_SQRT_2PI * np.exp(-0.5 * z * z)


def _standardised_bounds(
    beta: np.ndarray, mu: np.ndarray, sigma: np.ndarray, u_max: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """(U_bar, (U_bar - mu) / sigma, (U_max - mu) / sigma), of a belief (n_tau,) or of each
    row of (N, n_tau) beliefs (U_bar (N,), the first (N, n_tau, n_pi)): a row's U_bar is its
    own product with mu (`_row_products`), so its bits do not depend on the other rows."""
    if math.isnan(u_max):
        raise ValueError("u_max must not be NaN")
    u_bar = _row_products(beta.reshape(-1, beta.shape[-1]), mu).max(axis=-1)
    u_bar = u_bar.reshape(beta.shape[:-1])
    if (u_max < u_bar).any():
        raise ValueError(
            f"u_max={u_max} is below U_bar={float(u_bar.max())}: the improvement interval is "
            "empty (u_max must bound the utilities from above)"
        )
    with np.errstate(over="ignore"):  # a huge z may become +-inf: the tails handle it exactly
        return u_bar, (u_bar[..., None, None] - mu) / sigma, (u_max - mu) / sigma


def bpr_pi_scores(
    belief: ArrayLike, means: ArrayLike, stds: ArrayLike, u_max: float = math.inf
) -> np.ndarray:
    """Scores of the BPR-EI rule, equation (8) of the paper, in closed form.

    score(pi) = integral_{U_bar}^{U_max} sum_tau beta(tau) P(U+ | tau, pi) dU+
              = sum_tau beta(tau) (Phi((U_max - mu[tau, pi]) / sigma[tau, pi])
                                   - Phi((U_bar - mu[tau, pi]) / sigma[tau, pi])).

    This is a probability of improvement, the probability that pi's utility lands in
    (U_bar, U_max); the BPR literature calls the rule "expected improvement" (BPR-EI). With
    U_max = inf it is sum_tau beta(tau) (1 - Phi((U_bar - mu) / sigma)), the shared selection
    rule of every detector.

    Args:
        belief: (n_tau,) probabilities beta(tau) (normalised here if they do not sum to 1).
        means: (n_tau, n_pi) means mu[tau, pi] of the performance models.
        stds: (n_tau, n_pi) stds sigma[tau, pi]; below MIN_STD (zero included) raised to it.
        u_max: the largest achievable utility, >= U_bar; math.inf for none.

    Returns:
        (n_pi,) float64 scores in [0, 1].

    Raises:
        ValueError: on bad shapes or values, or u_max < U_bar.
    """
    beta, mu, sigma = _check(belief, means, stds)
    _, lo, hi = _standardised_bounds(beta, mu, sigma, u_max)
    return beta @ _normal_mass(lo, hi)


def bpr_ei_scores(
    belief: ArrayLike, means: ArrayLike, stds: ArrayLike, u_max: float = math.inf
) -> np.ndarray:
    """Scores of a true expected-improvement rule, in closed form.

    score(pi) = sum_tau beta(tau) E[(U - U_bar) 1{U_bar < U < U_max}],  U ~ N(mu, sigma**2),
              = sum_tau beta(tau) ((mu - U_bar) (Phi(a) - Phi(b)) + sigma (phi(b) - phi(a))),
    with mu = mu[tau, pi], sigma = sigma[tau, pi], b = (U_bar - mu) / sigma,
    a = (U_max - mu) / sigma and phi the standard normal density. Like equation (8), it
    integrates over (U_bar, U_max) only: utility above U_max counts for nothing. With
    U_max = inf it is the classic EI, sum_tau beta(tau) ((mu - U_bar) (1 - Phi(b)) + sigma phi(b)).
    Its arguments and errors are `bpr_pi_scores`'s.

    Returns:
        (n_pi,) float64 scores, >= 0, in utility units.
    """
    beta, mu, sigma = _check(belief, means, stds)
    u_bar, lo, hi = _standardised_bounds(beta, mu, sigma, u_max)
    per_pair = (mu - u_bar) * _normal_mass(lo, hi) + sigma * (
        _std_normal_pdf(lo) - _std_normal_pdf(hi)
    )
    # the two terms nearly cancel far in the upper tail; the true value is >= 0
    return beta @ np.maximum(per_pair, 0.0)


def select(scores: ArrayLike) -> int:
    """argmax of the scores, ties going to the lowest index.

    Args:
        scores: (n_pi,) scores, no NaN.

    Returns:
        The chosen policy's index.
    """
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 1 or s.size == 0 or np.isnan(s).any():
        raise ValueError("scores must be a non-empty 1-D array without NaN")
    return int(np.argmax(s))  # np.argmax returns the first maximum


def bpr_pi(
    belief: ArrayLike, means: ArrayLike, stds: ArrayLike, u_max: float = math.inf
) -> tuple[int, np.ndarray]:
    """The BPR-EI choice of equation (8): pi* = argmax_pi `bpr_pi_scores` (a probability of
    improvement), ties to the lowest index.

    Args:
        belief: (n_tau,) probabilities beta(tau).
        means: (n_tau, n_pi) means of the performance models.
        stds: (n_tau, n_pi) stds of the performance models.
        u_max: the largest achievable utility, >= U_bar; math.inf for none.

    Returns:
        (index of pi*, the (n_pi,) scores).
    """
    scores = bpr_pi_scores(belief, means, stds, u_max)
    return select(scores), scores


def bpr_pi_choices(
    beliefs: ArrayLike, means: ArrayLike, stds: ArrayLike, u_max: float = math.inf
) -> np.ndarray:
    """`bpr_pi`'s choice for every row of (N, n_tau) beliefs at once, each with the bits that
    `bpr_pi` gives it alone: the elementwise work is done for all rows together, and each
    row's two sums over tau as `bpr_pi` makes them (`_row_products`).

    Returns:
        (N,) int64 indices of pi*.
    """
    beta, mu, sigma = _check(beliefs, means, stds)
    if beta.ndim != 2:
        raise ValueError(f"beliefs must be rows (N, {mu.shape[0]}), got {beta.shape}")
    _, lo, hi = _standardised_bounds(beta, mu, sigma, u_max)
    mass = _normal_mass(lo, hi)
    # np.argmax returns the first maximum, as `select` (no NaN: the masses are clipped).
    return _row_products(beta, mass).argmax(axis=-1).astype(np.int64)


def _row_products(beta: np.ndarray, m: np.ndarray) -> np.ndarray:
    """(N, n_pi) `beta[i] @ m` (or `beta[i] @ m[i]` for (N, n_tau, n_pi) m) of every row of
    (N, n_tau) `beta`: a stack of (1, n_tau) @ (n_tau, n_pi) products, which numpy hands row by
    row to the kernel that `b @ m` calls for one row, so each row has the bits it has alone
    (equal on 150,000 random rows in 50 batches of 1 to 3,000)."""
    return (beta[:, np.newaxis, :] @ m)[:, 0]


def bpr_ei(
    belief: ArrayLike, means: ArrayLike, stds: ArrayLike, u_max: float = math.inf
) -> tuple[int, np.ndarray]:
    """The true-EI choice: pi* = argmax_pi `bpr_ei_scores`, ties to the lowest index; its
    arguments and what it returns as `bpr_pi`'s."""
    scores = bpr_ei_scores(belief, means, stds, u_max)
    return select(scores), scores
