"""Gaussian models of a detection signal: fitting, log-densities and normal tails.

The performance model P(U | tau, pi), the reconstruction accuracy model Omega(W | tau, pi, x) and
the planning similarity model Theta(Q | tau, pi, x) of the paper (sections 2.2 and 3.1) are all
one Gaussian per (tau, pi) pair. Everything here is float64 numpy and broadcasts, so the
likelihoods of one signal under every tau come out of one call on arrays of means and stds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

MIN_STD = 1e-12
"""Smallest standard deviation `log_pdf` uses: a std of zero (or below this) is raised to it.

A Gaussian with zero variance has a density of +inf at its mean and 0 (log -inf) everywhere else,
which would kill a belief; with the std raised to MIN_STD the log-density stays finite.
"""

# |z| is clipped here so that z**2 stays finite: a signal 1e150 sigma away is as impossible as
# one 1e300 sigma away, and the log-density must not become -inf.
_Z_MAX = 1e150
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
# Above this z, log_sf uses the asymptotic series; below it math.erfc is accurate and > 0
# (erfc(z / sqrt 2) only underflows near z = 37.5), and the series' error is under 2e-12 here.
_Z_ASYMPTOTIC = 30.0


def _erfc(x: np.ndarray) -> np.ndarray:
    """math.erfc (C's erfc) of every element: the floats of np.vectorize(math.erfc), which
    costs twice as much on the few numbers a selection asks about."""
    return np.fromiter(map(math.erfc, x.ravel().tolist()), np.float64, x.size).reshape(x.shape)


@dataclass(frozen=True)
class Gaussian:
    """A univariate normal distribution N(mean, std**2) over one signal.

    Attributes:
        mean: the mean.
        std: the standard deviation, >= 0.
    """

    mean: float
    std: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mean) and math.isfinite(self.std)) or self.std < 0:
            raise ValueError(f"Gaussian needs a finite mean and std >= 0, got {self}")

    def log_pdf(self, x: ArrayLike) -> np.ndarray:
        """log N(x; mean, std**2), see `log_pdf`."""
        return log_pdf(x, self.mean, self.std)


def fit_gaussian(samples: ArrayLike, std_floor: float) -> Gaussian:
    """Fits a Gaussian to signal samples by maximum likelihood, with a floor on the std.

    mean = sum_i x_i / n and std = max(sqrt(sum_i (x_i - mean)**2 / n), std_floor), i.e. the
    ddof=0 sample std. The floor is there because a (tau, pi) pair that always returns the same
    value would otherwise give a zero variance, and then every later signal that differs from
    that value, however slightly, would have likelihood 0 under this pair.

    Args:
        samples: the observed signals, any shape, at least one, all finite.
        std_floor: the smallest std to return, finite and >= 0.

    Returns:
        The fitted Gaussian.

    Raises:
        ValueError: on no samples, non-finite samples or a bad floor.
    """
    x = np.asarray(samples, dtype=np.float64).ravel()
    if x.size == 0:
        raise ValueError("fit_gaussian needs at least one sample")
    if not np.all(np.isfinite(x)):
        raise ValueError("fit_gaussian got a non-finite sample")
    if not (math.isfinite(std_floor) and std_floor >= 0):
        raise ValueError(f"std_floor must be finite and >= 0, got {std_floor}")
    return Gaussian(mean=float(np.mean(x)), std=max(float(np.std(x, ddof=0)), float(std_floor)))


def log_pdf(x: ArrayLike, mean: ArrayLike, std: ArrayLike) -> np.ndarray:
    """Log-density of a normal distribution, vectorised.

    log N(x; mu, sigma**2) = -z**2 / 2 - log(sigma) - log(2 pi) / 2, with z = (x - mu) / sigma.

    The arguments broadcast against each other, e.g. one signal against (n_tau,) arrays of means
    and stds gives the signal's log-likelihood under every type. sigma below `MIN_STD` (zero
    included) is raised to MIN_STD and |z| is clipped at 1e150, so finite inputs always give a
    finite result: never NaN, never -inf, even 1e6 sigma away from a zero-std Gaussian.

    Args:
        x: the signal(s).
        mean: the mean(s) mu.
        std: the standard deviation(s) sigma.

    Returns:
        float64 array of the broadcast shape (0-d for scalar inputs).
    """
    x = np.asarray(x, dtype=np.float64)
    mu = np.asarray(mean, dtype=np.float64)
    sigma = np.maximum(np.asarray(std, dtype=np.float64), MIN_STD)
    with np.errstate(over="ignore"):  # x - mu may overflow to +-inf; the clip below handles it
        z = np.clip((x - mu) / sigma, -_Z_MAX, _Z_MAX)
    return -0.5 * z * z - np.log(sigma) - _LOG_SQRT_2PI


def normal_sf(z: ArrayLike) -> np.ndarray:
    """Standard normal survival function 1 - Phi(z) = erfc(z / sqrt 2) / 2, vectorised.

    Computed with erfc rather than 1 - Phi(z), so the upper tail keeps its relative precision
    (down to about z = 37, where it underflows to 0).

    Args:
        z: standardised value(s); +-inf allowed.

    Returns:
        float64 array of the same shape, in [0, 1].
    """
    return 0.5 * _erfc(np.asarray(z, dtype=np.float64) / math.sqrt(2.0))


def normal_cdf(z: ArrayLike) -> np.ndarray:
    """Standard normal CDF Phi(z) = 1 - sf(z) = sf(-z), accurate in the lower tail.

    Args:
        z: standardised value(s); +-inf allowed.

    Returns:
        float64 array of the same shape, in [0, 1].
    """
    return normal_sf(-np.asarray(z, dtype=np.float64))


def log_sf(z: ArrayLike) -> np.ndarray:
    """Log of the standard normal survival function, log(1 - Phi(z)), without underflow.

    z < 0: log1p(-Phi(z)), with Phi(z) = erfc(-z / sqrt 2) / 2.
    0 <= z <= 30: log(erfc(z / sqrt 2) / 2).
    z > 30: the asymptotic (Mills ratio) expansion
        log(1 - Phi(z)) = log phi(z) - log z + log(1 - 1/z**2 + 3/z**4 - 15/z**6 + 105/z**8 + ...),
    whose truncation error is below 945 / z**10 < 2e-12.

    Args:
        z: standardised value(s); +-inf allowed.

    Returns:
        float64 array of the same shape, <= 0; -inf only at z = +inf or where the true value is
        below the most negative float (z beyond about 1e154).
    """
    z = np.asarray(z, dtype=np.float64)
    out = np.empty_like(z)
    low = z < 0
    mid = (z >= 0) & (z <= _Z_ASYMPTOTIC)
    high = z > _Z_ASYMPTOTIC
    out[low] = np.log1p(-0.5 * _erfc(-z[low] / math.sqrt(2.0)))
    out[mid] = np.log(0.5 * _erfc(z[mid] / math.sqrt(2.0)))
    zh = z[high]
    with np.errstate(over="ignore", invalid="ignore"):  # z**2 -> inf gives the right -inf
        r = 1.0 / (zh * zh)
        series = r * (-1.0 + r * (3.0 + r * (-15.0 + r * 105.0)))
        out[high] = -0.5 * zh * zh - np.log(zh) - _LOG_SQRT_2PI + np.log1p(series)
    out[np.isnan(z)] = np.nan
    return out


def log_cdf(z: ArrayLike) -> np.ndarray:
    """Log of the standard normal CDF, log Phi(z) = log_sf(-z), without underflow.

    Args:
        z: standardised value(s); +-inf allowed.

    Returns:
        float64 array of the same shape, <= 0.
    """
    return log_sf(-np.asarray(z, dtype=np.float64))
