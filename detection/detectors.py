"""The detectors: one small interface, Bayes-Lab, its baselines and two references.

A detector holds a belief over the opponent types tau (the predators' policies), chooses the
response policy pi for the next episode, and updates its belief from the episode's signals
(`detection.signals`). The response to type i is policy i. No detector ever reads the true
type; the references `oracle` and `lag1-oracle` are told it explicitly through `reveal`
(`Reference`), and only they are.

A detector is its plain methods and nothing else. The runner plays many detectors side by
side; for the built-in classes it may do the work of many instances at once
(`detection.kernels`), with the bits of these methods.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections import deque
from typing import ClassVar

import numpy as np

from detection.belief import belief_probs, uniform_log_belief, update_log_belief
from detection.gaussian import log_pdf, normal_cdf
from detection.novelty import cusum_update, novelty_flag, saw_any_log_likelihoods
from detection.selection import bpr_pi
from detection.signal_models import OfflineModels, RewardLikelihood, check_reward_likelihood
from detection.signals import SIGNALS, EpisodeSignals, MoveEvidence, StepSignals
from detection.state_rows import RowState
from detection.step_beliefs import (
    cached_bpr_ei,
    enqueue,
    okr_step,
    start_okr_episode,
    step_log_beliefs,
)

UNKNOWN = -1
"""The type of a segment played by an opponent the library does not hold ("none of these"): what
`Reference.reveal` is told then, and what the experiment's accounting calls it."""

NOVELTY_NATS = 3.0
"""h of the episode-level move-based novelty test (`detection.novelty`), in nats: the evidence
of an episode is its seen moves and whether any was seen. On 30 runs of interval 10, seed 42
(tuned on), novel `chaser` and `ambush` (examples/), 90 novel segments, `bayes-lab-sync` with
h = 2, 3, 5, 7 and 10 flagged 0.956, 0.944, 0.922, 0.911 and 0.911 of the segments within 3
episodes, with false alarms on 0.012, 0.002, 0.004, 0.006 and 0.006 of the library types'
episodes (a lower h also clears the flag sooner once a library type is back); with the seen
moves alone, 0.900-0.911 whatever h."""

STEP_NOVELTY_NATS = 10.0
"""h of the step forms' test, on each step's seen moves. On 5 runs of interval 10, seed 42
(tuned on), h = 3, 5, 7 and 10 gave `bayes-lab-sync-step` false alarms on 0.018, 0.011, 0.010
and 0.014 of the steps and a median delay of 61-65 steps: not separated; 10 is kept."""

BELIEF_FLOOR = 0.01
"""beta <- max(beta, floor) / sum after every update, as in the BPR literature ([J] uses 0.01):
it bounds how long the belief takes to follow a switch."""

STEP_FLOOR = 1e-4
"""The belief floor of this project's step-level detectors, after every step's update: a
switch is rarer per step than per episode (one in 400-1200 steps at the paper's intervals).
On 10 runs of interval 10, seed 42 (the seed this was tuned on), `ideal-observer-step`'s
median switch latency was 56 steps with a floor of 1e-3, 51 with 1e-4 and 1e-5 (90th
percentile 464, 119, 106)."""


class Detector(ABC):
    """Chooses a response policy per episode and updates a belief over the opponent types.

    A detector of your own subclasses this, sets `name` and `needs`, implements `reset`,
    `choose`, `update` and `belief` (and `novel`, if it can say "none of these"), and is made
    known to the experiment with `register`.
    """

    name: ClassVar[str]
    """Its name in `DETECTORS`, ExperimentConfig.detectors and on the command line."""
    needs: ClassVar[frozenset[str]] = frozenset()
    """The optional signals its updates read: fields of `EpisodeSignals` named in `SIGNALS`."""

    def __init__(self, models: OfflineModels, *,
                 reward_likelihood: RewardLikelihood = "split") -> None:
        if "moves" in self.needs and (models.move_noise is None or models.move_models is None):
            raise ValueError("the library's offline models have no synced planning models: "
                             "run `bayeslab offline --library PATH` on it again")
        self.models = models
        self.n_types = models.performance.mean.shape[0]
        # How the BPR family's belief update reads u; Bayes-ToMoP keeps its paper's Gaussian.
        check_reward_likelihood(reward_likelihood)
        self.reward_likelihood = reward_likelihood
        self.reset()

    @abstractmethod
    def reset(self) -> None:
        """Forget everything learned online (start of a run)."""

    @abstractmethod
    def choose(self) -> int:
        """The response policy for the next episode."""

    @abstractmethod
    def update(self, signals: EpisodeSignals) -> None:
        """Update the belief with the signals of the episode just played."""

    @abstractmethod
    def belief(self) -> np.ndarray:
        """(n_tau,) current belief; its argmax is the detected type."""

    def novel(self) -> bool:
        """The "none of these" flag: the detector holds that no library type plays now (after
        its last update). A detector that never decides so leaves it False."""
        return False


class StepDetector(Detector):
    """A detector that also updates its belief and may switch the response at every step.

    The experiment plays it step by step (in the shared world of the response it plays, until
    it switches: `detection.step_play`): `choose` at the episode's start, then at every step
    `choose_step` (the response that acts now) and, after the step, `update_step` with the
    step's `StepSignals`; at the episode's end `update` with the episode's signals (policy: the
    last response played; reward and caught only).
    """

    @abstractmethod
    def choose_step(self) -> int:
        """The response policy for the coming step."""

    @abstractmethod
    def update_step(self, signals: StepSignals) -> None:
        """Update the belief with the signals of the step just played."""


class _BPRFamily(Detector):
    """Belief in log space, BPR-EI (equation (8), a probability of improvement) over P. The
    belief reads u by `reward_likelihood` (`OfflineModels.reward_log_likelihood`); a member
    adds its own signals' log-likelihoods (`log_likelihoods`)."""

    log_belief: np.ndarray
    """(n_tau,) log beta(tau)."""

    def reset(self) -> None:
        self.log_belief = uniform_log_belief(self.n_types)

    def choose(self) -> int:
        p = self.models.performance
        return bpr_pi(self.belief(), p.mean, p.std, self.models.u_max)[0]

    def belief(self) -> np.ndarray:
        return belief_probs(self.log_belief)

    def log_likelihoods(self, signals: EpisodeSignals) -> list[np.ndarray]:
        """The (n_tau,) log-likelihoods of the episode's signals that the update adds."""
        return [self.models.reward_log_likelihood(signals.reward, signals.caught, signals.policy,
                                                  self.reward_likelihood)]

    def update(self, signals: EpisodeSignals) -> None:
        self.before_update(signals)
        self.log_belief = update_log_belief(self.log_belief, self.log_likelihoods(signals),
                                            BELIEF_FLOOR)
        self.after_update(signals)

    def before_update(self, signals: EpisodeSignals) -> None:
        """What a member reads of the signals before the belief's update."""

    def after_update(self, signals: EpisodeSignals) -> None:
        """What a member reads of the signals after the belief's update."""


class _SignalModelFamily(_BPRFamily):
    """P with one more signal under its offline Gaussian model: the signal and the model of
    `OfflineModels` share the name `signal`, which is what the detector `needs`."""

    signal: ClassVar[str]

    def log_likelihoods(self, signals: EpisodeSignals) -> list[np.ndarray]:
        value = getattr(signals, self.signal)
        if value is None:
            raise ValueError(f"{self.name} needs the {self.signal!r} signal")
        model = getattr(self.models, self.signal)
        return [*super().log_likelihoods(signals), model.log_likelihood(value, signals.policy)]


class BayesLab(_SignalModelFamily):
    """Bayes-Lab: P with the planning similarity model Theta, equation (10). Uses neither the
    predators' actions nor their observations online."""

    name = "bayes-lab"
    signal = "similarity"
    needs = frozenset({signal})


class BayesLabA(_SignalModelFamily):
    """Bayes-Lab (A): P with the reconstruction accuracy model Omega, equation (9). The
    predators' actions are observed, their observations are not."""

    name = "bayes-lab-a"
    signal = "accuracy"
    needs = frozenset({signal})


class BayesLabAAll(_SignalModelFamily):
    """Bayes-Lab (A) with every opponent model: P with Omega(W | tau, pi, x) for all x of the
    library, not only the x paired with the policy played (this project's variant, not the
    paper's equation (9)). Each x_i reconstructs tau_i's actions best whatever the prey plays,
    so the w of all x together point at the type even when the policy played is not its
    response. Needs the predators' actions, as Bayes-Lab (A) does."""

    name = "bayes-lab-a-all"
    signal = "library_accuracy"
    needs = frozenset({signal})


class _RewardNovelty(_BPRFamily):
    """BPR+'s test for a new opponent strategy (Hernandez-Leal et al., 2016), which Deep BPR+
    keeps: every model explains the recent rewards poorly, i.e. the reward lies outside every
    model's central 98% (|z| > 2.326 for all tau under P) for `novelty_window` episodes in a row.
    The flag (`novel`) holds from that episode on while the rewards stay so; `novelty_events`
    counts how often it was raised. No policy is added (`bayeslab extend` learns one)."""

    novelty_window: ClassVar[int] = 3
    novelty_z: ClassVar[float] = 2.326

    def reset(self) -> None:
        super().reset()
        self.novelty_events = 0
        self._poorly_explained = 0

    def before_update(self, signals: EpisodeSignals) -> None:
        p = self.models.performance
        z = np.abs(signals.reward - p.mean[:, signals.policy]) / p.std[:, signals.policy]
        self._poorly_explained = self._poorly_explained + 1 if z.min() > self.novelty_z else 0
        if self._poorly_explained == self.novelty_window:
            self.novelty_events += 1

    def novel(self) -> bool:
        return self._poorly_explained >= self.novelty_window


class BPRPlus(_RewardNovelty):
    """BPR+ (Hernandez-Leal et al., 2016): the performance model P alone, with its test for a
    new opponent strategy (`_RewardNovelty`)."""

    name = "bpr-plus"


class _MoveNovelty(_BPRFamily):
    """The move-based novelty test (`detection.novelty`): a CUSUM per type of the seen moves'
    log-likelihood under "none of these" (`detection.planning.none_of_these`) against the
    type's, over episodes; the flag when every type's exceeds `novelty_nats`. The evidence
    also holds whether the prey saw any predator move (`detection.novelty.
    saw_any_log_likelihoods`, with the library's offline rates; left out for a library fitted
    before them). A member names the seen moves' evidence its belief and test read
    (`move_signal`: "moves" or "ideal"), and whether its belief also reads the reward
    (`with_reward`)."""

    move_signal: ClassVar[str]
    with_reward: ClassVar[bool] = True
    novelty_nats: ClassVar[float] = NOVELTY_NATS

    cusum: np.ndarray
    """(n_tau,) the test's statistic of every type."""

    def reset(self) -> None:
        super().reset()
        self.cusum = np.zeros(self.n_types)

    def log_likelihoods(self, signals: EpisodeSignals) -> list[np.ndarray]:
        evidence: MoveEvidence | None = getattr(signals, self.move_signal)
        if evidence is None:
            raise ValueError(f"{self.name} needs the {self.move_signal!r} signal")
        reward = super().log_likelihoods(signals) if self.with_reward else []
        return [*reward, evidence.log_likelihood]

    def after_update(self, signals: EpisodeSignals) -> None:
        evidence: MoveEvidence | None = getattr(signals, self.move_signal)
        if evidence is None:
            return
        log_types, log_none = evidence.log_likelihood, evidence.none_log_likelihood
        unseen = self.models.unseen_probability
        if unseen is not None and evidence.seen is not None:
            saw_types, saw_none = saw_any_log_likelihoods(unseen[:, signals.policy],
                                                          evidence.seen == 0)
            log_types, log_none = log_types + saw_types, log_none + saw_none
        if not math.isnan(log_none):  # no alternative given: no test
            self.cusum = cusum_update(self.cusum[np.newaxis], np.array([[log_none]]),
                                      np.asarray(log_types)[np.newaxis], self.novelty_nats)[0]

    def novel(self) -> bool:
        return bool(novelty_flag(self.cusum, self.novelty_nats))


class DeepBPRPlus(_RewardNovelty):
    """Deep BPR+ (Zheng et al., 2018): the rectified belief
    beta_t(tau) ∝ L_t(tau) P(u_t | tau, pi_t) beta_{t-1}(tau), L_t = softmax_tau(l_t), with l_t
    the (tempered) log-likelihood of the predator moves seen inside the vision radius under the
    learned opponent models rho_tau. An episode with no sighting has l_t = 0: plain BPR+. A new
    opponent is flagged by BPR+'s test (`_RewardNovelty`), as in its paper."""

    name = "deep-bpr-plus"
    needs = frozenset({"sightings"})

    def log_likelihoods(self, signals: EpisodeSignals) -> list[np.ndarray]:
        l_t = signals.sightings
        if l_t is None:
            raise ValueError("deep-bpr-plus needs the sighting log-likelihoods")
        top = l_t.max()
        log_softmax = l_t - top - math.log(np.exp(l_t - top).sum())
        return [*super().log_likelihoods(signals), log_softmax]


class BayesLabSync(_MoveNovelty):
    """Bayes-Lab with a planning world that keeps up (this project's method, not the paper's):
    beta(tau) ∝ P(u | tau, pi) prod_m p(y_m | tau) beta(tau), with the BPR family's belief
    floor and BPR-EI.

    Equation (10) scores one number, q, the drift of an env_p forked at the episode's true start
    and replayed open loop with the played pair's reconstructed actions, under a Gaussian Theta.
    Here env_p is put back where the prey sees things before every step and asked one step
    ahead (`detection.planning`): every predator move the prey saw, y_m, is scored against the
    planning world's prediction for each of the five moves, weighted by every type's move model
    P_tau(a | o) (`detection.move_networks`), on the same steps. Only the prey's observations and
    actions are read: no predator action, no predator observation, not even where the
    predators start. The planning noise and the move models are fitted offline
    (`OfflineModels.move_noise`, `.move_models`), and the likelihood is taken as it is,
    untempered, as the ideal observer takes the scripted policies'. (Scored instead under the
    library's VAE opponent models x_tau, whose move probabilities come from the prey's whole
    history and are often sure and wrong, it detected 0.972 at interval 10 on 500 runs of seed
    9000, and its step form needed tempering by 1/2 and followed a switch 22 steps later than
    the ideal observer, median.)
    """

    name = "bayes-lab-sync"
    move_signal = "moves"
    needs = frozenset({move_signal})


def _cached_choice(detector: _StepBPR | BayesOKR, state: np.ndarray, *,
                   from_log: bool = False) -> int:
    """`cached_bpr_ei` of one step form on its `state`, its `cached` and `choice` updated."""
    cached, choice = detector.cached[np.newaxis], np.array([detector.choice])
    (detector.choice,) = cached_bpr_ei(state[np.newaxis], cached, choice, detector.models,
                                       from_log=from_log).tolist()
    detector.cached = cached[0]
    return detector.choice


class _StepBPR(StepDetector):
    """The step-level form of a BPR-family detector whose evidence is per step: the belief takes
    each step's log-likelihoods of the seen moves (`move_signal`: "moves" or "ideal") with the
    STEP_FLOOR, the response is BPR-EI's choice on the current belief at every step, and the
    move-based novelty test (as `_MoveNovelty`'s, over steps) runs on the same evidence. The
    episode's end adds nothing: the reward model P(u | tau, pi) is fitted to one response
    played through a whole episode, which these do not do. (For `bayes-lab-sync-step` on 10
    runs of interval 10, seed 42, with the VAE models' move probabilities tempered by 1/2,
    adding the reward's split likelihood at the end gave detection 0.963, 0.990 of the
    oracle's reward and a median switch latency of 68 steps, against 0.973, 0.995 and 65
    without.)"""

    move_signal: ClassVar[str]
    step_floor: ClassVar[float] = STEP_FLOOR
    novelty_nats: ClassVar[float] = STEP_NOVELTY_NATS

    log_belief = RowState()
    """(n_tau,) log beta(tau)."""
    cusum = RowState()
    """(n_tau,) the novelty test's statistic of every type."""
    cached = RowState()
    """(n_tau,) the log belief of BPR-EI's last choice (`cached_bpr_ei`)."""
    choice = RowState()
    """That choice (-1: none yet)."""

    def reset(self) -> None:
        self.log_belief = uniform_log_belief(self.n_types)
        self.cusum = np.zeros(self.n_types)
        self.cached, self.choice = np.full(self.n_types, np.nan), -1

    def choose(self) -> int:
        return self.choose_step()

    def choose_step(self) -> int:
        return _cached_choice(self, self.log_belief, from_log=True)

    def update_step(self, signals: StepSignals) -> None:
        evidence: MoveEvidence | None = getattr(signals, self.move_signal)
        if evidence is None:
            raise ValueError(f"{self.name} needs the step's {self.move_signal!r} signal")
        log_belief, cusum = step_log_beliefs(
            self.log_belief[np.newaxis], self.cusum[np.newaxis],
            np.asarray(evidence.log_likelihood, dtype=np.float64)[np.newaxis],
            np.array([evidence.none_log_likelihood], dtype=np.float64),
            self.step_floor, self.novelty_nats)
        self.log_belief, self.cusum = log_belief[0], cusum[0]

    def update(self, signals: EpisodeSignals) -> None:
        pass

    def belief(self) -> np.ndarray:
        return belief_probs(self.log_belief)

    def novel(self) -> bool:
        return bool(novelty_flag(self.cusum, self.novelty_nats))


class BayesLabSyncStep(_StepBPR):
    """`bayes-lab-sync` at every step: each step's seen moves, scored in the synced planning
    world under every type's move model, update the belief at once, untempered, and the
    response follows the belief within the episode (STEP_FLOOR after every step).

    On 10 runs of interval 10, seed 42 (tuned on), tempering the step's log-likelihood by 1,
    0.7 and 0.5 gave median switch latencies of 51, 51 and 58 steps (`ideal-observer-step`:
    51) and per-step detection of 0.946, 0.940 and 0.939 (0.949).
    """

    name = "bayes-lab-sync-step"
    move_signal = "moves"
    needs = frozenset({move_signal})


class BayesOKR(StepDetector):
    """The intra-episode belief of Bayes-OKR / CBPR (Chen et al., 2022), as its public code has
    it ([C] `algorithms/cbpr.py`, `_update_xi`, `_update_zeta`, `_update_beta`; baselines.md).

    Within an episode, a queue Q of the last `queue_length` predator moves the prey saw (each
    scored by Deep BPR+'s learned models rho_tau, on the move read off the displacement):
        P(Q | tau) = (prod_Q rho_tau(a | o) + eps) / (sum_tau' prod_Q rho_tau'(a | o) + n eps),
        xi(tau) ∝ P(Q | tau) xi(tau)   (at every step a new move enters Q),
        zeta = rho^t beta + (1 - rho^t) xi,   then xi <- zeta,
    with t the step in the episode; the response is re-selected from zeta at every step (by
    BPR-EI, the rule every detector here shares; [C] takes zeta's argmax). At the episode's
    end beta <- xi, then the Bayes update with the episodic reward under P (read as the BPR
    family reads it, `reward_likelihood`; [C] uses the Gaussian P). Constants from
    [C]: queue 20, rho 0.1, eps 1e-7, floor 0.001 after each normalisation.
    """

    name = "bayes-okr"
    needs = frozenset({"sightings"})
    queue_length: ClassVar[int] = 20
    rho: ClassVar[float] = 0.1
    eps: ClassVar[float] = 1e-7
    floor: ClassVar[float] = 0.001

    log_belief = RowState()
    """(n_tau,) log beta(tau) between episodes."""
    beta, xi, zeta = RowState(), RowState(), RowState()
    """(n_tau,) each: the belief at the episode's start, xi and zeta."""
    t = RowState()
    """The steps taken in the episode."""
    queue, queued = RowState(), RowState()
    """Q: (queue, n_tau) the log rho_tau of the last `queued` seen moves, oldest first."""
    cached, choice = RowState(), RowState()
    """The zeta of BPR-EI's last choice and that choice (`cached_bpr_ei`)."""

    def reset(self) -> None:
        self.log_belief = uniform_log_belief(self.n_types)
        self.cached, self.choice = np.full(self.n_types, np.nan), -1
        self._start_episode()

    def _start_episode(self) -> None:
        self.beta, self.xi, self.zeta, self.t = start_okr_episode(self.log_belief)
        self.queue, self.queued = np.zeros((self.queue_length, self.n_types)), 0

    def choose(self) -> int:
        return self.choose_step()  # `reset` or the last `update` started the episode

    def choose_step(self) -> int:
        return _cached_choice(self, self.zeta)

    def update_step(self, signals: StepSignals) -> None:
        if signals.sightings is None:
            raise ValueError("bayes-okr needs the sightings' log-probabilities")
        queue, queued = enqueue(self.queue[np.newaxis], np.array([self.queued]),
                                signals.sightings, np.zeros(len(signals.sightings), np.int64))
        self.queue, self.queued, self.t = queue[0], int(queued[0]), self.t + 1
        xi, zeta = okr_step(queue, np.array([len(signals.sightings) > 0]),
                            self.xi[np.newaxis], self.beta[np.newaxis], np.array([self.t]),
                            type(self))
        self.xi, self.zeta = xi[0], zeta[0]

    def update(self, signals: EpisodeSignals) -> None:
        self.log_belief = np.log(self.xi)
        reward = self.models.reward_log_likelihood(signals.reward, signals.caught,
                                                   signals.policy, self.reward_likelihood)
        self.log_belief = update_log_belief(self.log_belief, [reward], self.floor)
        self._start_episode()

    def belief(self) -> np.ndarray:
        return self.zeta


class BayesToMoP(Detector):
    """Bayes-ToMoP (Yang et al., 2019), in the order of its authors' code (baselines.md).

    Zero-order belief b0 over tau; first-order belief b1 over pi (what the opponent believes of
    the prey); confidence c1; flag F ("the opponent reasons like BPR"); a window of the last
    `window` outcomes. Zero-sum: the predators' return is V = -U. While F = 1 the predicted
    opponent choice tau_hat pulls the belief used for selection; when the window's win rate drops
    below delta, F flips. A win is an episode in which the prey is never caught. Constants from
    [T]: c1 starts at 0.2, lambda 0.3, likelihood floor 1e-4, window 26 (its soccer value);
    delta is 0.8 of the best responses' offline win rate (their own 0.65 assumes wins are
    common). F starts at 1, as the method starts by assuming a reasoning opponent.
    """

    name = "bayes-tomop"
    c1_start: ClassVar[float] = 0.2
    rate: ClassVar[float] = 0.3
    likelihood_floor: ClassVar[float] = 1e-4
    window: ClassVar[int] = 26

    def __init__(self, models: OfflineModels, *,
                 reward_likelihood: RewardLikelihood = "split") -> None:
        best_win = np.diag(models.win_rate).mean()
        self.delta = 0.8 * float(best_win)
        super().__init__(models, reward_likelihood=reward_likelihood)

    def reset(self) -> None:
        n = self.n_types
        self.b0 = np.full(n, 1.0 / n)
        self.b1 = np.full(n, 1.0 / n)
        self.c1 = self.c1_start
        self.reasoning = True
        self.outcomes: deque[bool] = deque(maxlen=self.window)
        self._tau_hat = 0
        self._policy = 0

    def _std(self) -> np.ndarray:
        return np.maximum(self.models.performance.std, 0.1)  # [T]'s variance floor 0.01

    def _predicted_opponent(self) -> int:
        # The opponent's own BPR step over V = -U: argmin_tau sum_pi b1(pi) Phi_V(V_bar; tau, pi).
        mean_v = -self.models.performance.mean
        v_bar = (mean_v @ self.b1).max()
        return int(np.argmin(normal_cdf((v_bar - mean_v) / self._std()) @ self.b1))

    def choose(self) -> int:
        self._tau_hat = self._predicted_opponent()
        if len(self.outcomes) == self.window and np.mean(self.outcomes) < self.delta:
            self.reasoning = not self.reasoning
            self.outcomes.clear()
        if self.reasoning:
            integrated = (1 - self.c1) * self.b0
            integrated[self._tau_hat] += self.c1
        else:
            integrated = self.b0
        p = self.models.performance
        self._policy = bpr_pi(integrated, p.mean, p.std, self.models.u_max)[0]
        return self._policy

    def update(self, signals: EpisodeSignals) -> None:
        p, std = self.models.performance, self._std()
        if self.reasoning:
            v_t = -signals.reward
            like_v = np.exp(log_pdf(v_t, -p.mean[self._tau_hat], std[self._tau_hat]))
            self.b1 = np.maximum(like_v * self.b1, self.likelihood_floor)
            self.b1 /= self.b1.sum()
        like_u = np.exp(log_pdf(signals.reward, p.mean[:, signals.policy], std[:, signals.policy]))
        self.b0 = np.maximum(like_u * self.b0, self.likelihood_floor)
        self.b0 /= self.b0.sum()
        if self.reasoning:
            win = not signals.caught
            self.c1 = (1 - self.rate) * self.c1 + self.rate * float(win)
            self.outcomes.append(win)

    def belief(self) -> np.ndarray:
        return self.b0.copy()


class Reference(Detector):
    """A detector that is told the truth: the experiment calls `reveal` with the true type
    before every episode. Only the library's own references are (`REFERENCES`); `register`
    refuses any other subclass, and a `reveal` method on any other detector is never called."""

    @abstractmethod
    def reveal(self, true_type: int) -> None:
        """Tell the reference the type of the coming episode (UNKNOWN: none of the library's)."""

    def _told(self, true_type: int | None) -> tuple[int, np.ndarray]:
        """The response and belief of a reference told `true_type`: its own response and a
        sure belief; for UNKNOWN or nothing yet, BPR-EI's choice under a uniform belief."""
        if true_type is None or true_type == UNKNOWN:
            uniform = np.full(self.n_types, 1.0 / self.n_types)
            p = self.models.performance
            return bpr_pi(uniform, p.mean, p.std, self.models.u_max)[0], uniform
        return true_type, np.eye(self.n_types)[true_type]


class Oracle(Reference):
    """Reference: always plays the response to the true type (told through `reveal`); told that
    the type is none of the library's, it flags novelty at once and plays BPR-EI's choice
    under a uniform belief."""

    name = "oracle"

    def reset(self) -> None:
        self._true = 0

    def reveal(self, true_type: int) -> None:
        self._true = true_type

    def choose(self) -> int:
        return self._told(self._true)[0]

    def update(self, signals: EpisodeSignals) -> None:
        pass

    def belief(self) -> np.ndarray:
        return self._told(self._true)[1]

    def novel(self) -> bool:
        return self._true == UNKNOWN


class IdealObserver(_MoveNovelty):
    """Reference: the Bayes-optimal reading of the prey's senses. Its belief is updated with the
    exact likelihood of the predator moves the prey saw under each type's true scripted policy
    and noise (`detection.ideal`, scored in the synced planning world), untempered, with the
    BPR family's floor so that it can follow a switch, and it chooses with BPR-EI. It reads the
    world's code; no detector may. Its belief reads the moves alone."""

    name = "ideal-observer"
    move_signal = "ideal"
    needs = frozenset({move_signal})
    with_reward = False


class IdealObserverStep(_StepBPR):
    """Reference: `ideal-observer` at every step (STEP_FLOOR after every step), its response
    following the belief within the episode."""

    name = "ideal-observer-step"
    move_signal = "ideal"
    needs = frozenset({move_signal})


class Lag1Oracle(Oracle):
    """Reference: plays the response to the previous episode's true type; in a run's first
    episode, the BPR-EI choice under a uniform belief."""

    name = "lag1-oracle"

    def reset(self) -> None:
        self._true: int | None = None
        self._previous: int | None = None

    def reveal(self, true_type: int) -> None:
        self._previous, self._true = self._true, true_type

    def choose(self) -> int:
        return self._told(self._previous)[0]

    def belief(self) -> np.ndarray:
        return self._told(self._previous)[1]

    def novel(self) -> bool:
        return self._previous == UNKNOWN


REFERENCES: frozenset[type[Detector]] = frozenset({Oracle, Lag1Oracle})
"""The detectors that are told the true type (`Reference`); no other may be."""

WORLD_CODE_SIGNALS = frozenset({"ideal"})
"""The signals computed from the opponents' scripted policies themselves (the world's code)."""

IDEAL_READERS: frozenset[type[Detector]] = frozenset({IdealObserver, IdealObserverStep})
"""The references that read `WORLD_CODE_SIGNALS`; no other detector may need them."""

DETECTORS: dict[str, type[Detector]] = {
    cls.name: cls
    for cls in (BayesLab, BayesLabA, BayesLabAAll, BPRPlus, DeepBPRPlus, BayesToMoP,
                BayesLabSync, BayesLabSyncStep, BayesOKR, Oracle, Lag1Oracle, IdealObserver,
                IdealObserverStep)
}
"""Every detector and reference, by its command-line name (and any added with `register`)."""


EIGHT_DETECTORS = ("bayes-lab", "bayes-lab-a", "bayes-lab-a-all", "bpr-plus", "deep-bpr-plus",
                   "bayes-tomop", "oracle", "lag1-oracle")
"""The paper's detectors and baselines with this project's `bayes-lab-a-all` and the two
oracles: the set the benchmarks time against the whole of `DETECTORS`."""


def register(cls: type[Detector]) -> type[Detector]:
    """Class decorator: make a detector of your own known by its `name` to `make_detector`,
    `detection.experiment.ExperimentConfig` and `bayeslab evaluate --plugin`.

    Raises:
        ValueError: no name, a name already taken by another class, an unknown need, or a
            need of the world's code (`WORLD_CODE_SIGNALS`) outside `IDEAL_READERS`.
    """
    if not (isinstance(cls, type) and issubclass(cls, Detector)):
        raise ValueError(f"{cls!r} is not a subclass of detection.detectors.Detector")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise ValueError(f"detector class {cls.__qualname__} has no name")
    if DETECTORS.get(name, cls) is not cls:
        raise ValueError(f"a detector named {name!r} is already registered "
                         f"({DETECTORS[name].__module__}.{DETECTORS[name].__qualname__})")
    if issubclass(cls, Reference) and cls not in REFERENCES:
        raise ValueError(f"detector {name!r} is a Reference: only the library's own references "
                         f"({', '.join(sorted(c.name for c in REFERENCES))}) are told the "
                         f"true type")
    _check_needs(cls)
    DETECTORS[name] = cls
    return cls


def _check_needs(cls: type[Detector]) -> None:
    """Refuse, in one line, needs no detector of `cls` may have: an unknown signal, or one
    that reads the world's code (`WORLD_CODE_SIGNALS`) outside `IDEAL_READERS`."""
    unknown = sorted(set(cls.needs) - set(SIGNALS))
    if unknown:
        raise ValueError(f"detector {cls.name!r} needs unknown signals {unknown}; known: "
                         f"{', '.join(SIGNALS)}")
    forbidden = sorted(set(cls.needs) & WORLD_CODE_SIGNALS)
    if forbidden and cls not in IDEAL_READERS:
        raise ValueError(f"detector {cls.name!r} needs {forbidden[0]!r}, which is computed "
                         "from the opponents' own code: only the library's references "
                         f"({', '.join(sorted(c.name for c in IDEAL_READERS))}) may read it")


def make_detector(name: str, models: OfflineModels, *,
                  reward_likelihood: RewardLikelihood = "split") -> Detector:
    """A fresh detector by name; a clear ValueError for an unknown one."""
    if name not in DETECTORS:
        raise ValueError(f"unknown detector {name!r}; known: {', '.join(DETECTORS)}")
    _check_needs(DETECTORS[name])  # `needs` may have changed since `register`
    return DETECTORS[name](models, reward_likelihood=reward_likelihood)
