"""The offline stage's losses: A2C's (equation 5), GAE, the VAE's reconstruction and MMD."""

from __future__ import annotations

import math

import pytest
import torch

from learning.losses import a2c_loss, gae, mmd2, rbf_kernel, reconstruction_loss, vae_loss


def test_rbf_kernel_hand_case():
    x = torch.tensor([[0.0, 0.0]])
    y = torch.tensor([[3.0, 4.0]])
    k = rbf_kernel(x, y, (5.0, 1.0))
    assert k.item() == pytest.approx(math.exp(-25 / 50) + math.exp(-25 / 2))


def test_mmd2_unbiased_and_biased_hand_case():
    x = torch.tensor([[0.0], [1.0]])
    y = torch.tensor([[0.0], [2.0]])
    e = math.exp
    # Unbiased: xx = k(0,1) = e^-1/2, yy = k(0,2) = e^-2, xy = (1 + e^-2 + 2 e^-1/2) / 4.
    unbiased = e(-0.5) + e(-2) - (1 + e(-2) + 2 * e(-0.5)) / 2
    assert mmd2(x, y, (1.0,)).item() == pytest.approx(unbiased)
    assert unbiased < 0  # the U-statistic can be negative
    # Biased keeps the diagonal: (1 - e^-1/2) / 2.
    assert mmd2(x, y, (1.0,), unbiased=False).item() == pytest.approx((1 - e(-0.5)) / 2)
    assert mmd2(x, x, (1.0, 2.0), unbiased=False).item() == pytest.approx(0.0, abs=1e-7)


def test_mmd2_separates_distributions_and_has_finite_gradients():
    g = torch.Generator().manual_seed(0)
    a = torch.randn(200, 3, generator=g)
    b = torch.randn(200, 3, generator=g)
    shifted = (torch.randn(200, 3, generator=g) + 2.0).requires_grad_()
    same = mmd2(a, b, (1.0, 2.0))
    far = mmd2(shifted, b, (1.0, 2.0))
    assert abs(same.item()) < 0.02
    assert far.item() > 0.3
    far.backward()
    assert torch.isfinite(shifted.grad).all()
    with pytest.raises(ValueError):
        mmd2(a[:1], b, (1.0,))
    with pytest.raises(ValueError):
        mmd2(a, b[:, :2], (1.0,))


def test_gae_hand_case():
    rewards = torch.tensor([[1.0], [2.0]])
    values = torch.tensor([[0.5], [1.0]])
    next_value = torch.tensor([3.0])
    # lambda = 0.5: delta = [1.4, 3.7]; A_1 = 3.7, A_0 = 1.4 + 0.9 * 0.5 * 3.7.
    adv, target = gae(rewards, values, next_value, gamma=0.9, gae_lambda=0.5)
    assert adv[:, 0].tolist() == pytest.approx([3.065, 3.7])
    assert target[:, 0].tolist() == pytest.approx([3.565, 4.7])
    # lambda = 0: the one-step target r + gamma V(o') of equation (5).
    adv, target = gae(rewards, values, next_value, gamma=0.9, gae_lambda=0.0)
    assert target[:, 0].tolist() == pytest.approx([1 + 0.9 * 1.0, 2 + 0.9 * 3.0])
    assert adv[:, 0].tolist() == pytest.approx([1.4, 3.7])
    # lambda = 1: the n-step return bootstrapped from next_value.
    _, target = gae(rewards, values, next_value, gamma=0.9, gae_lambda=1.0)
    assert target[0, 0].item() == pytest.approx(1 + 0.9 * 2 + 0.81 * 3)


def test_a2c_loss_hand_case_equation_5():
    logits = torch.log(torch.tensor([[0.5, 0.25, 0.25]]))
    value = torch.tensor([1.0], requires_grad=True)
    # r = 1, gamma = 0.5, V(o', z') = 2: target 2, advantage 1.
    adv, target = gae(torch.tensor([[1.0]]), value.detach()[None], torch.tensor([2.0]),
                      gamma=0.5, gae_lambda=0.0)
    assert (adv.item(), target.item()) == (1.0, 2.0)
    loss = a2c_loss(logits, value, torch.tensor([0]), adv[0], target[0], ent_coef=0.1)
    ln2 = math.log(2)
    assert loss.value.item() == pytest.approx(0.5)
    assert loss.policy.item() == pytest.approx(ln2)
    assert loss.entropy.item() == pytest.approx(1.5 * ln2)
    assert loss.total.item() == pytest.approx(0.5 + ln2 - 0.1 * 1.5 * ln2)
    loss.total.backward()
    assert value.grad.item() == pytest.approx(-1.0)  # d/dV 0.5 (target - V)^2


def test_a2c_loss_gradient_only_through_log_prob_and_value():
    logits = torch.zeros(2, 5, requires_grad=True)
    values = torch.zeros(2)
    advantages = torch.tensor([1.0, 0.0], requires_grad=True)
    loss = a2c_loss(logits, values, torch.tensor([2, 4]), advantages, torch.zeros(2),
                    ent_coef=0.0)
    loss.total.backward()
    assert advantages.grad is None  # the advantage is a constant
    # d(-A log softmax)/dlogits at uniform logits: -(onehot - 1/5) * A / batch.
    expected = torch.full((5,), 0.1)
    expected[2] = -0.4
    assert torch.allclose(logits.grad[0], expected)
    assert torch.allclose(logits.grad[1], torch.zeros(5))


def test_reconstruction_and_vae_loss_hand_case():
    pred = torch.zeros(1, 3, 2)
    target = torch.ones(1, 3, 2)
    logits = torch.zeros(1, 3, 5)
    actions = torch.tensor([[0, 1, 4]])
    mse, ce = reconstruction_loss(pred, logits, target, actions)
    assert mse.item() == pytest.approx(1.0)
    assert ce.item() == pytest.approx(math.log(5))
    z = torch.tensor([[0.0], [1.0]])
    prior = torch.tensor([[0.0], [2.0]])
    loss = vae_loss(pred, logits, target, actions, z, prior, mmd_lambda=10.0, bandwidths=(1.0,),
                    obs_coef=2.0, action_coef=0.5)
    assert loss.total.item() == pytest.approx(2.0 + 0.5 * math.log(5)
                                              + 10.0 * mmd2(z, prior, (1.0,)).item())
