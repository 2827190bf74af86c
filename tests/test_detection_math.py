"""The pure math of detection: Gaussian models, log-space belief updates, BPR-PI / BPR-EI."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from detection.belief import belief_probs, uniform_log_belief, update_log_belief
from detection.gaussian import (
    MIN_STD,
    Gaussian,
    fit_gaussian,
    log_cdf,
    log_pdf,
    log_sf,
    normal_cdf,
    normal_sf,
)
from detection.references import (
    reference_bpr_pi,
    reference_normal_sf,
    reference_scores,
)
from detection.selection import (
    bpr_ei,
    bpr_ei_scores,
    bpr_pi,
    bpr_pi_choices,
    bpr_pi_scores,
    optimal_estimated_utility,
    select,
)

FAST = settings(max_examples=40, deadline=None)
LOG_2PI_HALF = 0.5 * math.log(2 * math.pi)


# --- Gaussian models ----------------------------------------------------------------------------


def test_fit_gaussian_is_the_ddof0_estimate():
    g = fit_gaussian([1.0, 2.0, 3.0, 4.0], std_floor=0.1)
    assert g == Gaussian(2.5, math.sqrt(1.25))


def test_fit_gaussian_on_constant_samples_gives_the_floor():
    g = fit_gaussian(np.full(50, 7.0), std_floor=0.5)
    assert g.mean == 7.0
    assert g.std == 0.5


def test_fit_gaussian_keeps_a_std_above_the_floor():
    assert fit_gaussian([0.0, 10.0], std_floor=0.5).std == 5.0


@pytest.mark.parametrize(
    ("samples", "floor"), [([], 1.0), ([1.0, math.nan], 1.0), ([1.0], -1.0), ([1.0], math.inf)]
)
def test_fit_gaussian_rejects_bad_input(samples, floor):
    with pytest.raises(ValueError):
        fit_gaussian(samples, floor)


def test_gaussian_rejects_negative_std():
    with pytest.raises(ValueError):
        Gaussian(0.0, -1.0)


def test_log_pdf_hand_values():
    assert log_pdf(1.0, 0.0, 1.0) == pytest.approx(-0.5 - LOG_2PI_HALF, rel=1e-15)
    assert log_pdf(3.0, 1.0, 2.0) == pytest.approx(-0.5 - math.log(2.0) - LOG_2PI_HALF)
    assert Gaussian(1.0, 2.0).log_pdf(3.0) == log_pdf(3.0, 1.0, 2.0)


def test_log_pdf_matches_the_density_and_broadcasts_over_all_types():
    rng = np.random.default_rng(0)
    means = rng.normal(0, 10, size=(4, 4))
    stds = rng.uniform(0.5, 5, size=(4, 4))
    got = log_pdf(2.0, means, stds)
    assert got.shape == (4, 4)
    density = np.exp(-0.5 * ((2.0 - means) / stds) ** 2) / (stds * math.sqrt(2 * math.pi))
    np.testing.assert_allclose(np.exp(got), density, rtol=1e-12)


def test_log_pdf_with_zero_std_is_finite_and_still_ranks_signals():
    at_mean = log_pdf(5.0, 5.0, 0.0)
    assert at_mean == pytest.approx(-math.log(MIN_STD) - LOG_2PI_HALF)
    far = log_pdf(np.array([5.0 + 1e-3, 5.0 + 1.0, 5.0 + 1e6]), 5.0, 0.0)
    assert np.all(np.isfinite(far))
    assert far[0] > far[1] > far[2]


def test_log_pdf_a_million_sigma_out_is_finite_and_exact():
    got = log_pdf(1e6, 0.0, 1.0)
    assert got == pytest.approx(-0.5e12 - LOG_2PI_HALF, rel=1e-15)


@FAST
@given(
    x=st.floats(-1e308, 1e308),
    mean=st.floats(-1e308, 1e308),
    std=st.floats(0.0, 1e308),
)
def test_log_pdf_is_finite_for_every_finite_input(x, mean, std):
    assert np.isfinite(log_pdf(x, mean, std))


def test_normal_sf_and_cdf_known_values():
    assert normal_sf(0.0) == 0.5
    assert normal_cdf(1.959963984540054) == pytest.approx(0.975, rel=1e-14)
    assert normal_sf(1.959963984540054) == pytest.approx(0.025, rel=1e-12)
    assert normal_sf(math.inf) == 0.0
    assert normal_cdf(-math.inf) == 0.0


def test_log_sf_matches_erfc_on_both_branches():
    # up to z = 37 erfc is still representable, so it checks the asymptotic branch (z > 30) too
    zs = np.concatenate([np.linspace(-10, 30, 81), [30.5, 31, 33, 35, 37]])
    direct = np.array(
        [
            math.log1p(-0.5 * math.erfc(-z / math.sqrt(2)))
            if z < 0
            else math.log(0.5 * math.erfc(z / math.sqrt(2)))
            for z in zs
        ]
    )
    np.testing.assert_allclose(log_sf(zs), direct, rtol=1e-12, atol=0)
    # and the tail probability itself to 1e-11 relative, which a coarser series would miss
    np.testing.assert_allclose(log_sf(zs) - direct, 0.0, atol=1e-11)


def test_log_sf_and_log_cdf_tails():
    assert log_sf(-math.inf) == 0.0
    assert log_sf(math.inf) == -math.inf
    # log(1 - Phi(-8)) = log1p(-6.2e-16): a naive log(1 - cdf) would lose every digit
    assert log_sf(-8.0) == pytest.approx(-0.5 * math.erfc(8 / math.sqrt(2)), rel=1e-12, abs=0)
    assert log_cdf(-1e3) == log_sf(1e3)
    mills = math.log1p(-1e-6 + 3e-12)
    assert log_cdf(-1e3) == pytest.approx(-5e5 - math.log(1e3) - LOG_2PI_HALF + mills, rel=1e-15)
    assert np.isnan(log_sf(math.nan))


@FAST
@given(z=st.floats(1.0, 1e100))
def test_log_sf_lies_between_the_mills_ratio_bounds(z):
    log_phi = -0.5 * z * z - LOG_2PI_HALF
    got = float(log_sf(z))
    slack = 1e-12 * abs(log_phi)
    assert log_phi + math.log(z / (1 + z * z)) - slack <= got <= log_phi - math.log(z) + slack


# --- belief updates -----------------------------------------------------------------------------


def test_uniform_log_belief():
    np.testing.assert_allclose(belief_probs(uniform_log_belief(4)), np.full(4, 0.25), rtol=1e-15)
    with pytest.raises(ValueError):
        uniform_log_belief(0)


def test_two_type_update_by_hand():
    # 0.25 * 0.6 = 0.15 and 0.75 * 0.1 = 0.075, so (2/3, 1/3)
    post = update_log_belief(np.log([0.25, 0.75]), np.log([0.6, 0.1]), floor=0.0)
    np.testing.assert_allclose(belief_probs(post), [2 / 3, 1 / 3], rtol=1e-14)
    assert math.log(np.sum(np.exp(post))) == pytest.approx(0.0, abs=1e-15)


def test_two_signals_multiply_like_equation_9():
    # Omega * P * prior: 0.9 * 0.2 = 0.18 and 0.3 * 0.3 = 0.09
    omega, perf = np.log([0.9, 0.3]), np.log([0.2, 0.3])
    post = update_log_belief(uniform_log_belief(2), [omega, perf], floor=0.0)
    np.testing.assert_allclose(belief_probs(post), [2 / 3, 1 / 3], rtol=1e-14)
    one_at_a_time = update_log_belief(update_log_belief(uniform_log_belief(2), omega, 0.0), perf, 0)
    np.testing.assert_allclose(post, one_at_a_time, rtol=1e-14)


def test_floor_lets_a_ruled_out_type_survive():
    # plain posterior (1, e^-1000); floored: (1, 0.01) / 1.01
    post = update_log_belief(uniform_log_belief(2), [0.0, -1000.0], floor=0.01)
    np.testing.assert_allclose(belief_probs(post), [1 / 1.01, 0.01 / 1.01], rtol=1e-14)


def test_underflowing_likelihoods_still_compare():
    post = update_log_belief(uniform_log_belief(2), [-2000.0, -2001.0], floor=0.0)
    e = math.e
    np.testing.assert_allclose(belief_probs(post), [e / (1 + e), 1 / (1 + e)], rtol=1e-14)


def test_all_minus_inf_keeps_the_prior():
    prior = np.log([0.7, 0.2, 0.1])
    post = update_log_belief(prior, np.full(3, -np.inf), floor=0.01)
    np.testing.assert_allclose(belief_probs(post), [0.7, 0.2, 0.1], rtol=1e-14)


def test_overflowing_sums_of_huge_log_likelihoods():
    both_impossible = update_log_belief(uniform_log_belief(2), np.full((2, 2), -1e308), 0.01)
    np.testing.assert_allclose(belief_probs(both_impossible), [0.5, 0.5], rtol=1e-14)
    second_wins = update_log_belief(
        uniform_log_belief(2), [[-1e308, -1e308], [-1e308, -1.0]], floor=0.01
    )
    np.testing.assert_allclose(belief_probs(second_wins), [0.01 / 1.01, 1 / 1.01], rtol=1e-14)


def test_dead_prior_becomes_uniform():
    post = update_log_belief(np.full(4, -np.inf), np.zeros(4), floor=0.01)
    np.testing.assert_allclose(belief_probs(post), np.full(4, 0.25), rtol=1e-14)


@pytest.mark.parametrize(
    ("prior", "lik", "floor"),
    [
        ([0.0, math.nan], [0.0, 0.0], 0.01),
        ([0.0, 0.0], [math.nan, 0.0], 0.01),
        ([0.0, 0.0], [math.inf, 0.0], 0.01),
        ([0.0, 0.0], [0.0, 0.0, 0.0], 0.01),
        ([0.0, 0.0], [0.0, 0.0], -0.1),
        ([0.0, 0.0], [0.0, 0.0], 0.6),
        ([], [], 0.0),
    ],
)
def test_update_rejects_bad_input(prior, lik, floor):
    with pytest.raises(ValueError):
        update_log_belief(prior, lik, floor)


def test_belief_probs_rejects_a_dead_belief():
    with pytest.raises(ValueError):
        belief_probs(np.full(3, -np.inf))


def test_signal_far_outside_zero_std_models_picks_the_nearest_type():
    means, stds = np.array([0.0, 1.0, 2.0, 3.0]), np.zeros(4)
    lik = log_pdf(1e6, means, stds)
    post = update_log_belief(uniform_log_belief(4), lik, floor=0.01)
    probs = belief_probs(post)
    assert np.all(np.isfinite(post))
    assert int(np.argmax(probs)) == 3
    np.testing.assert_allclose(probs, np.array([0.01, 0.01, 0.01, 1.0]) / 1.03, rtol=1e-12)


extreme_log_lik = st.one_of(
    st.sampled_from([-np.inf, -1e308, -1e300, -745.2, -1e-300, 0.0]),
    st.floats(-1e308, 0.0),
)


@FAST
@given(
    prior=st.lists(st.one_of(st.just(-np.inf), st.floats(-1e308, 0.0)), min_size=4, max_size=4),
    lik=st.lists(st.lists(extreme_log_lik, min_size=4, max_size=4), min_size=1, max_size=3),
    floor=st.floats(1e-4, 0.25),
)
def test_update_is_never_nan_normalised_and_floored(prior, lik, floor):
    post = update_log_belief(prior, lik, floor)
    assert post.shape == (4,)
    assert np.all(np.isfinite(post))
    probs = np.exp(post)
    assert np.sum(probs) == pytest.approx(1.0, abs=1e-12)
    assert np.all(probs >= floor / (1 + 4 * floor) * (1 - 1e-12))


@FAST
@given(
    prior=st.lists(st.floats(1e-3, 1.0), min_size=4, max_size=4),
    lik=st.lists(st.floats(1e-3, 1.0), min_size=4, max_size=4),
    floor=st.floats(0.0, 0.25),
)
def test_update_matches_bayes_rule_in_probability_space(prior, lik, floor):
    p = np.array(prior) / np.sum(prior)
    expected = p * np.array(lik)
    expected /= expected.sum()
    expected = np.maximum(expected, floor)
    expected /= expected.sum()
    got = belief_probs(update_log_belief(np.log(p), np.log(lik), floor))
    np.testing.assert_allclose(got, expected, rtol=1e-10)


# --- selection ----------------------------------------------------------------------------------


def numeric_scores(beta, mu, sigma, u_max):
    """(PI, EI) scores by trapezoidal integration of each Gaussian over (U_bar, u_max)."""
    u_bar = np.max(beta @ mu)
    pi_scores = np.zeros(mu.shape[1])
    ei_scores = np.zeros(mu.shape[1])
    for t in range(mu.shape[0]):
        for p in range(mu.shape[1]):
            m, s = mu[t, p], sigma[t, p]
            lo, hi = max(u_bar, m - 12 * s), min(u_max, m + 12 * s)  # beyond 12 sigma: < 1e-32
            if hi <= lo:
                continue
            x = np.linspace(lo, hi, 40001)
            pdf = np.exp(-0.5 * ((x - m) / s) ** 2) / (s * math.sqrt(2 * math.pi))
            pi_scores[p] += beta[t] * np.trapezoid(pdf, x)
            ei_scores[p] += beta[t] * np.trapezoid((x - u_bar) * pdf, x)
    return pi_scores, ei_scores


BETA3 = np.array([0.5, 0.3, 0.2])
MU3 = np.array([[10.0, 4.0, 7.0], [2.0, 9.0, 6.0], [1.0, 3.0, 8.0]])
SIGMA3 = np.array([[1.0, 2.0, 0.5], [3.0, 1.0, 2.0], [0.7, 1.5, 4.0]])


@pytest.mark.parametrize("u_max", [math.inf, 12.0, 8.0])
def test_scores_match_numerical_integration(u_max):
    num_pi, num_ei = numeric_scores(BETA3, MU3, SIGMA3, u_max)
    np.testing.assert_allclose(bpr_pi_scores(BETA3, MU3, SIGMA3, u_max), num_pi, atol=1e-8)
    np.testing.assert_allclose(bpr_ei_scores(BETA3, MU3, SIGMA3, u_max), num_ei, atol=1e-8)


def test_pi_with_infinite_u_max_is_the_shared_selection_rule():
    u_bar = optimal_estimated_utility(BETA3, MU3)
    assert u_bar == pytest.approx(max(BETA3 @ MU3))
    phi = np.vectorize(lambda z: 0.5 * (1 + math.erf(z / math.sqrt(2))))
    expected = BETA3 @ (1 - phi((u_bar - MU3) / SIGMA3))
    np.testing.assert_allclose(bpr_pi_scores(BETA3, MU3, SIGMA3), expected, rtol=1e-12)


def test_hand_case_one_hot_belief():
    mu = np.array([[10.0, 0.0], [0.0, 10.0]])
    sigma = np.ones((2, 2))
    index, scores = bpr_pi([0.0, 1.0], mu, sigma)
    assert index == 1
    assert scores[1] == pytest.approx(0.5, rel=1e-15)  # U_bar = 10 = mu: half the mass above
    assert scores[0] == pytest.approx(0.5 * math.erfc(10 / math.sqrt(2)), rel=1e-12, abs=0)
    _, capped = bpr_pi([0.0, 1.0], mu, sigma, u_max=12.0)
    assert capped[1] == pytest.approx(0.5 * math.erf(2 / math.sqrt(2)), rel=1e-12)


def test_zero_stds_pi_and_ei_disagree_by_hand():
    # U_bar = max(1.5, 1.5) = 1.5. PI: each policy beats it under one type -> (0.5, 0.5), tie -> 0.
    # EI: pi0 gains 0.5 under tau1, pi1 gains 1.5 under tau0 -> (0.25, 0.75) -> 1.
    mu = np.array([[1.0, 3.0], [2.0, 0.0]])
    sigma = np.zeros((2, 2))
    pi_index, pi_scores = bpr_pi([0.5, 0.5], mu, sigma)
    ei_index, ei_scores = bpr_ei([0.5, 0.5], mu, sigma)
    np.testing.assert_allclose(pi_scores, [0.5, 0.5], rtol=1e-15)
    np.testing.assert_allclose(ei_scores, [0.25, 0.75], rtol=1e-12)
    assert (pi_index, ei_index) == (0, 1)


def test_bpr_pi_choices_of_rows_are_each_rows_own_bpr_pi():
    # Each row's choice with the bits `bpr_pi` gives it alone: rows near a tie (two policies
    # with one performance model) would tell a sum over tau rounded otherwise.
    rng = np.random.default_rng(4)
    means = rng.normal(5.0, 3.0, (4, 4))
    means[:, 3] = means[:, 2]
    stds = rng.uniform(0.5, 3.0, (4, 4))
    stds[:, 3] = stds[:, 2]
    beliefs = rng.dirichlet(np.full(4, 0.3), size=3000)
    beliefs[::3] = np.where(rng.random((1000, 4)) < 0.4, 1e-4, beliefs[::3])
    for u_max in (math.inf, float(means.max() + 1.0)):
        alone = [bpr_pi(b, means, stds, u_max)[0] for b in beliefs]
        assert bpr_pi_choices(beliefs, means, stds, u_max).tolist() == alone
        assert bpr_pi_choices(beliefs[:1], means, stds, u_max).tolist() == alone[:1]


def test_ties_go_to_the_lowest_index():
    mu = np.tile(np.array([[3.0], [5.0]]), (1, 3))
    index, scores = bpr_pi([0.5, 0.5], mu, np.ones_like(mu))
    assert index == 0 and scores[0] == scores[1] == scores[2]
    assert select([1.0, 3.0, 3.0]) == 1


def test_more_types_than_policies():
    rng = np.random.default_rng(1)
    mu, sigma = rng.normal(0, 5, (4, 3)), rng.uniform(0.5, 3, (4, 3))
    beta = np.full(4, 0.25)
    index, scores = bpr_ei(beta, mu, sigma)
    assert scores.shape == (3,) and index == int(np.argmax(scores))


@pytest.mark.parametrize("u_max", [0.0, math.nan])
def test_u_max_below_u_bar_is_rejected(u_max):
    with pytest.raises(ValueError):
        bpr_pi_scores([0.5, 0.5], [[1.0, 2.0], [3.0, 4.0]], np.ones((2, 2)), u_max)


def test_selection_rejects_bad_shapes():
    with pytest.raises(ValueError):
        bpr_pi_scores([0.5, 0.5], np.ones((3, 2)), np.ones((3, 2)))
    with pytest.raises(ValueError):
        bpr_ei_scores([0.5, 0.5], np.ones((2, 2)), np.ones((2, 3)))


@FAST
@given(
    mu=st.lists(st.floats(-20, 20), min_size=16, max_size=16),
    sigma=st.lists(st.floats(0.1, 10), min_size=16, max_size=16),
    weights=st.lists(st.floats(0.01, 1.0), min_size=4, max_size=4),
    headroom=st.one_of(st.just(math.inf), st.floats(0.0, 30.0)),
)
def test_closed_forms_match_integration_on_random_models(mu, sigma, weights, headroom):
    mu, sigma = np.reshape(mu, (4, 4)), np.reshape(sigma, (4, 4))
    beta = np.array(weights) / np.sum(weights)
    u_max = optimal_estimated_utility(beta, mu) + headroom
    num_pi, num_ei = numeric_scores(beta, mu, sigma, u_max)
    pi_scores = bpr_pi_scores(beta, mu, sigma, u_max)
    ei_scores = bpr_ei_scores(beta, mu, sigma, u_max)
    assert np.all((pi_scores >= 0) & (pi_scores <= 1))
    np.testing.assert_allclose(pi_scores, num_pi, atol=1e-7)
    np.testing.assert_allclose(ei_scores, num_ei, atol=1e-6)


@FAST
@given(
    mu=st.lists(st.floats(-1e6, 1e6), min_size=16, max_size=16),
    sigma=st.lists(st.sampled_from([0.0, 1e-300, 1e-9, 1.0, 1e6]), min_size=16, max_size=16),
    weights=st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4).filter(lambda w: sum(w) > 0),
)
def test_scores_are_finite_for_degenerate_models(mu, sigma, weights):
    mu, sigma = np.reshape(mu, (4, 4)), np.reshape(sigma, (4, 4))
    for rule in (bpr_pi, bpr_ei):
        index, scores = rule(weights, mu, sigma)
        assert np.all(np.isfinite(scores)) and np.all(scores >= 0)
        assert 0 <= index < 4


# --- the fast paths against the code they replaced, float for float ---------------------------

def _awkward_z(rng, n):
    """Standardised values on every branch: both tails, zeros of both signs, the asymptotic
    threshold of log_sf (30), erfc's underflow (37.5), huge, infinite and NaN."""
    special = np.array([0.0, -0.0, 30.0, np.nextafter(30.0, 31.0), 37.5, 38.0, -38.0, 1e10,
                        -1e10, 1e300, -1e300, np.inf, -np.inf, np.nan, 5e-324, -5e-324])
    return np.concatenate([special, rng.normal(0, 3, n), rng.uniform(-60, 60, n),
                           rng.standard_cauchy(n)])


def test_normal_tails_are_the_vectorized_erfc_float_for_float():
    z = _awkward_z(np.random.default_rng(2), 400)
    for shaped in (z, z.reshape(4, -1), z.reshape(4, -1).T, z[5], np.float64(z[7]), 1.5):
        expected = reference_normal_sf(shaped)
        assert np.asarray(normal_sf(shaped)).tobytes() == np.asarray(expected).tobytes()
        assert type(normal_sf(shaped)) is type(expected)
    assert normal_sf(np.zeros((0, 3))).shape == (0, 3)
    assert normal_cdf(z).tobytes() == reference_normal_sf(-z).tobytes()
    with np.errstate(divide="ignore"):
        low, mid = z < 0, (z >= 0) & (z <= 30.0)
        assert log_sf(z)[low].tobytes() == np.log1p(-reference_normal_sf(-z[low])).tobytes()
        assert log_sf(z)[mid].tobytes() == np.log(reference_normal_sf(z[mid])).tobytes()
    assert np.isnan(log_sf(z)[np.isnan(z)]).all()


@pytest.mark.parametrize("u_max", [math.inf, "headroom", "tight"])
def test_selection_scores_are_the_first_versions_float_for_float(u_max):
    rng = np.random.default_rng(5)
    for trial in range(300):
        n_tau, n_pi = rng.integers(1, 6, 2)
        scale = 10.0 ** rng.integers(-3, 7)
        mu = rng.normal(0, scale, (n_tau, n_pi))
        sigma = rng.choice([0.0, 1e-300, 1e-9, 0.1, 1.0, scale, 1e6], (n_tau, n_pi))
        beta = rng.dirichlet(np.ones(n_tau)) * rng.choice([1.0, 3.0])
        beta[rng.random(n_tau) < 0.2] = 0.0
        if beta.sum() == 0:
            beta[0] = 1.0
        if trial % 7 == 0:  # ties and zeros in the models
            mu[:, -1], sigma[:, 0] = mu[:, 0], 0.0
        u_bar = optimal_estimated_utility(beta, mu)
        cap = {"headroom": u_bar + abs(rng.normal(0, scale)), "tight": u_bar}.get(u_max, u_max)
        old_pi, old_ei = reference_scores(beta, mu, sigma, cap)
        assert bpr_pi_scores(beta, mu, sigma, cap).tobytes() == old_pi.tobytes()
        assert bpr_ei_scores(beta, mu, sigma, cap).tobytes() == old_ei.tobytes()
        assert bpr_pi(beta, mu, sigma, cap)[0] == reference_bpr_pi(beta, mu, sigma, cap)[0]


def test_selection_remembers_upper_ends_by_their_bits():
    mu, sigma = MU3.copy(), SIGMA3.copy()
    first = bpr_pi_scores(BETA3, mu, sigma, 12.0)
    mu[0, 0] = 11.0  # the same arrays, changed in place: another upper end
    assert bpr_pi_scores(BETA3, mu, sigma, 12.0).tobytes() == reference_scores(
        BETA3, mu, sigma, 12.0)[0].tobytes()
    mu[0, 0] = MU3[0, 0]
    assert bpr_pi_scores(BETA3, mu, sigma, 12.0).tobytes() == first.tobytes()


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_log_vectors_refuse_exactly_nan_and_plus_inf(bad):
    prior = np.log([0.5, 0.25, 0.25])
    assert np.isfinite(update_log_belief(prior, [-np.inf, 0.0, -1.0], 0.1)).all()  # -inf: fine
    with pytest.raises(ValueError, match="NaN or \\+inf"):
        update_log_belief(prior, [0.0, bad, -1.0], 0.0)
    with pytest.raises(ValueError, match="NaN or \\+inf"):
        belief_probs([0.0, bad, -1.0])
