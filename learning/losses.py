"""The offline stage's losses as small pure functions (paper, sections 2.1, 2.3 and 3.1).

* `mmd2`: squared maximum mean discrepancy with a sum of RBF kernels, the regulariser
  lambda * MMD^2(q(z | phi), N(0, I)) of equation (4) (as in InfoVAE and LIAM).
* `reconstruction_loss` and `vae_loss`: the opponent model's loss, equation (4).
* `gae` and `a2c_loss`: the response policy's loss, equation (5), with generalised advantage
  estimation (GAE) for the advantage and the value target; `gae_lambda=0` gives exactly the
  one-step target r + gamma * V(o', z') of equation (5), `gae_lambda=1` n-step returns.

Every function is deterministic given its inputs; randomness (the prior samples of `mmd2`) is
passed in by the caller.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor
from torch.nn import functional as F


def rbf_kernel(x: Tensor, y: Tensor, bandwidths: Sequence[float]) -> Tensor:
    """Sum of Gaussian (RBF) kernels between every row of x and every row of y.

    k(x, y) = sum_h exp(-||x - y||^2 / (2 h^2)) over the bandwidths h.

    Args:
        x: (n, d) samples.
        y: (m, d) samples.
        bandwidths: one or more kernel widths h > 0 (same units as the samples).

    Returns:
        (n, m) kernel matrix.
    """
    if not bandwidths:
        raise ValueError("rbf_kernel needs at least one bandwidth")
    # ||x||^2 + ||y||^2 - 2 x.y by one matrix product (clamped: rounding can dip below 0).
    squared = (x.square().sum(-1, keepdim=True) + y.square().sum(-1).unsqueeze(0)
               - 2.0 * x @ y.T).clamp_min(0.0)
    return sum(torch.exp(-squared / (2.0 * h * h)) for h in bandwidths)


def mmd2(x: Tensor, y: Tensor, bandwidths: Sequence[float], *, unbiased: bool = True) -> Tensor:
    """Squared maximum mean discrepancy between two samples (the D_MMD term of equation (4)).

    With kernel k (`rbf_kernel`), the unbiased U-statistic (Gretton et al., 2012, eq. 3) is

        MMD_u^2 = 1/(n(n-1)) sum_{i != j} k(x_i, x_j) + 1/(m(m-1)) sum_{i != j} k(y_i, y_j)
                  - 2/(nm) sum_{i, j} k(x_i, y_j),

    which can be slightly negative; the biased V-statistic (`unbiased=False`) keeps the diagonal
    terms and divides by n^2 and m^2, and is never negative. In the opponent model's loss
    x holds encoder samples z ~ q(z | phi) and y samples of the prior N(0, I) drawn from a
    caller-seeded generator.

    Args:
        x: (n, d) samples of the first distribution; n >= 2 when unbiased.
        y: (m, d) samples of the second distribution; m >= 2 when unbiased.
        bandwidths: RBF kernel widths, summed (a multi-scale kernel).
        unbiased: the U-statistic (default) or the biased V-statistic.

    Returns:
        Scalar tensor, differentiable with respect to x and y.
    """
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(f"mmd2 needs (n, d) and (m, d) samples, got {tuple(x.shape)} and "
                         f"{tuple(y.shape)}")
    n, m = x.shape[0], y.shape[0]
    both = torch.cat([x, y])
    k = rbf_kernel(both, both, bandwidths)
    kxx, kyy, kxy = k[:n, :n], k[n:, n:], k[:n, n:]
    if not unbiased:
        return kxx.mean() + kyy.mean() - 2.0 * kxy.mean()
    if n < 2 or m < 2:
        raise ValueError("the unbiased MMD^2 needs at least two samples of each distribution")
    xx = (kxx.sum() - kxx.diagonal().sum()) / (n * (n - 1))
    yy = (kyy.sum() - kyy.diagonal().sum()) / (m * (m - 1))
    return xx + yy - 2.0 * kxy.mean()


class VAELoss(NamedTuple):
    """The opponent model's loss (equation (4)) and its parts, each a scalar tensor."""

    total: Tensor
    """observation_mse * obs_coef + action_ce * action_coef + mmd_lambda * mmd2."""
    observation_mse: Tensor
    """Mean squared error of the reconstructed predator observations (normalised units)."""
    action_ce: Tensor
    """Mean cross-entropy of the reconstructed predator actions (nats)."""
    mmd2: Tensor
    """MMD^2 between the encoder's samples and the prior's."""


def reconstruction_loss(
    predicted_obs: Tensor, action_logits: Tensor, target_obs: Tensor, target_actions: Tensor
) -> tuple[Tensor, Tensor]:
    """The negative log-likelihood part of equation (4): -E_q[log p(phi_-1 | z)].

    The opponents' observations are modelled as Gaussians of fixed variance (so the NLL is a
    mean squared error up to constants) and their actions as categoricals (cross-entropy).

    Args:
        predicted_obs: (..., k, d) decoded observations of the k predators.
        action_logits: (..., k, n_actions) decoded action logits.
        target_obs: (..., k, d) the predators' true observations (same units as predicted_obs).
        target_actions: (..., k) int64 the predators' true actions.

    Returns:
        (observation MSE, action cross-entropy), each the mean over every element.
    """
    mse = F.mse_loss(predicted_obs, target_obs)
    ce = F.cross_entropy(action_logits.reshape(-1, action_logits.shape[-1]),
                         target_actions.reshape(-1))
    return mse, ce


def vae_loss(
    predicted_obs: Tensor,
    action_logits: Tensor,
    target_obs: Tensor,
    target_actions: Tensor,
    z: Tensor,
    prior_z: Tensor,
    *,
    mmd_lambda: float,
    bandwidths: Sequence[float],
    obs_coef: float = 1.0,
    action_coef: float = 1.0,
) -> VAELoss:
    """The opponent model's loss, equation (4): reconstruction + lambda * MMD^2(q(z), N(0, I)).

    Args:
        predicted_obs: (..., k, d) decoded predator observations.
        action_logits: (..., k, n_actions) decoded predator action logits.
        target_obs: (..., k, d) true predator observations.
        target_actions: (..., k) true predator actions.
        z: (n, latent) samples of q(z | phi) (reparameterised, so gradients reach the encoder).
        prior_z: (m, latent) samples of N(0, I) from a caller-seeded generator.
        mmd_lambda: the scaling parameter lambda of equation (4).
        bandwidths: RBF kernel widths of the MMD.
        obs_coef: weight of the observation MSE.
        action_coef: weight of the action cross-entropy.

    Returns:
        The total and its parts.
    """
    mse, ce = reconstruction_loss(predicted_obs, action_logits, target_obs, target_actions)
    divergence = mmd2(z, prior_z, bandwidths)
    total = obs_coef * mse + action_coef * ce + mmd_lambda * divergence
    return VAELoss(total, mse, ce, divergence)


def gae(
    rewards: Tensor, values: Tensor, next_value: Tensor, *, gamma: float, gae_lambda: float
) -> tuple[Tensor, Tensor]:
    """Generalised advantage estimates and value targets over one rollout.

    delta_t = r_t + gamma * V(o_{t+1}, z_{t+1}) - V(o_t, z_t) (the TD error of equation (5)),
    A_t = sum_k (gamma * lambda)^k delta_{t+k}, and the value target is A_t + V(o_t, z_t).
    With gae_lambda = 0 the target is the one-step r_t + gamma * V(o_{t+1}, z_{t+1}) of
    equation (5); with gae_lambda = 1 it is the n-step return bootstrapped from next_value.

    The T steps must lie inside one episode (no episode boundary within the rollout): this world
    never terminates and truncates every world at the same step, and the trainer cuts rollouts so
    that they end at a truncation at the latest, bootstrapping from the final observation there.

    Args:
        rewards: (T, N) rewards.
        values: (T, N) V(o_t, z_t) (treated as constants).
        next_value: (N,) V(o_T, z_T), the bootstrap after the last step.
        gamma: discount factor.
        gae_lambda: GAE's lambda in [0, 1].

    Returns:
        (advantages (T, N), value targets (T, N)), both without gradient.
    """
    rewards, values, next_value = rewards.detach(), values.detach(), next_value.detach()
    advantages = torch.empty_like(rewards)
    running = torch.zeros_like(next_value)
    following = next_value
    for t in range(rewards.shape[0] - 1, -1, -1):
        delta = rewards[t] + gamma * following - values[t]
        running = delta + gamma * gae_lambda * running
        advantages[t] = running
        following = values[t]
    return advantages, advantages + values


class A2CLoss(NamedTuple):
    """The response policy's loss (equation (5)) and its parts, each a scalar tensor."""

    total: Tensor
    """vf_coef * value + policy - ent_coef * entropy."""
    value: Tensor
    """Mean of 0.5 * (target - V(o, z))^2."""
    policy: Tensor
    """Mean of -A * log pi(a | o, z)."""
    entropy: Tensor
    """Mean entropy H(pi(. | o, z)) (nats)."""


def a2c_loss(
    logits: Tensor,
    values: Tensor,
    actions: Tensor,
    advantages: Tensor,
    targets: Tensor,
    *,
    ent_coef: float,
    vf_coef: float = 1.0,
) -> A2CLoss:
    """The A2C loss of equation (5), averaged over a batch of transitions.

    L = 0.5 * (target - V(o, z))^2 - A * log pi(a | o, z) - beta * H(pi(. | o, z)),

    where target = r + gamma * V(o', z') in equation (5) (or a GAE target from `gae`), and the
    advantage A and the target are constants (no gradient).

    Args:
        logits: (..., n_actions) policy logits for each transition.
        values: (...) V(o, z), with gradient.
        actions: (...) int64 actions taken.
        advantages: (...) advantage estimates A.
        targets: (...) value targets.
        ent_coef: the entropy weight beta.
        vf_coef: extra weight of the value term (1.0 gives equation (5) exactly).

    Returns:
        The total and its parts.
    """
    log_probs = F.log_softmax(logits, dim=-1)
    chosen = log_probs.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    entropy = -(log_probs.exp() * log_probs).sum(-1).mean()
    value = 0.5 * (targets.detach() - values).square().mean()
    policy = -(advantages.detach() * chosen).mean()
    total = vf_coef * value + policy - ent_coef * entropy
    return A2CLoss(total, value, policy, entropy)
