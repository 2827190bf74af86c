"""Plain implementations of the fast paths, which the fast code must equal bit for bit: the
tests check it against them, and the benchmarks time it against them."""

from __future__ import annotations

import math

import numpy as np
import torch

from detection.gaussian import MIN_STD
from learning.agent import Agent
from learning.networks import pad_rows

_REFERENCE_ERFC = np.vectorize(math.erfc, otypes=[np.float64])


def reference_normal_sf(z):
    """`detection.gaussian.normal_sf` in its plain form: np.vectorize over math.erfc."""
    return 0.5 * _REFERENCE_ERFC(np.asarray(z, dtype=np.float64) / math.sqrt(2.0))


def reference_normal_mass(lo, hi):
    """`detection.selection._normal_mass` in its plain form: every tail of every pair, then
    the one that fits."""
    upper = reference_normal_sf(lo) - reference_normal_sf(hi)
    lower = reference_normal_sf(-hi) - reference_normal_sf(-lo)
    middle = 1.0 - reference_normal_sf(hi) - reference_normal_sf(-lo)
    mass = np.where(lo >= 0, upper, np.where(hi <= 0, lower, middle))
    return np.clip(mass, 0.0, 1.0)


def reference_scores(belief, means, stds, u_max=math.inf):
    """(`bpr_pi_scores`, `bpr_ei_scores`) in their plain form, checks included."""
    beta = np.asarray(belief, dtype=np.float64)
    mu = np.asarray(means, dtype=np.float64)
    sigma = np.asarray(stds, dtype=np.float64)
    if mu.ndim != 2 or mu.size == 0 or sigma.shape != mu.shape or beta.shape != mu.shape[:1]:
        raise ValueError("bad shapes")
    if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(sigma))):
        raise ValueError("means and stds must be finite")
    if not np.all(np.isfinite(beta)) or np.any(beta < 0) or np.sum(beta) <= 0:
        raise ValueError("belief must be finite, >= 0 and not all zero")
    beta, sigma = beta / np.sum(beta), np.maximum(sigma, MIN_STD)
    if math.isnan(u_max):
        raise ValueError("u_max must not be NaN")
    u_bar = float(np.max(beta @ mu))
    if u_max < u_bar:
        raise ValueError("u_max below U_bar")
    with np.errstate(over="ignore"):
        lo, hi = (u_bar - mu) / sigma, (u_max - mu) / sigma
        mass = reference_normal_mass(lo, hi)
        pdf_lo = (1.0 / math.sqrt(2.0 * math.pi)) * np.exp(-0.5 * lo * lo)
        pdf_hi = (1.0 / math.sqrt(2.0 * math.pi)) * np.exp(-0.5 * hi * hi)
    per_pair = (mu - u_bar) * mass + sigma * (pdf_lo - pdf_hi)
    return beta @ mass, beta @ np.maximum(per_pair, 0.0)


def reference_bpr_pi(belief, means, stds, u_max=math.inf):
    """`detection.selection.bpr_pi` in its plain form: (index, scores)."""
    scores = reference_scores(belief, means, stds, u_max)[0]
    if scores.ndim != 1 or scores.size == 0 or np.any(np.isnan(scores)):
        raise ValueError("scores must be a non-empty 1-D array without NaN")
    return int(np.argmax(scores)), scores


def reference_act(agent: Agent, obs: np.ndarray) -> np.ndarray:
    """`Agent.act` in its plain form: through the modules, each network computing the
    observation features itself, on the batch padded to `MIN_ROWS` rows as every network call
    of the library is."""
    n = len(obs)
    o = pad_rows(torch.as_tensor(np.asarray(obs, dtype=np.float32)))
    mean, logvar, state = agent.model.encode_step(o, pad_rows(agent._prev),
                                                  pad_rows(agent._state, 1))
    agent._state = state[:, :n]
    mean, logvar = mean[:n], logvar[:n]
    z = mean if agent.greedy else agent.model.sample(mean, logvar, agent.generator)
    logits = agent.policy.logits(o, pad_rows(z))[:n]
    if agent.greedy:
        actions = logits.argmax(-1)
    else:
        actions = torch.multinomial(torch.softmax(logits, -1), 1, generator=agent.generator)[:, 0]
    agent._prev = actions
    return actions.numpy().astype(np.int64)
