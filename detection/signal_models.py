"""The offline models of Algorithm 1 as arrays: one Gaussian per (tau, pi) for each signal."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

from detection.gaussian import log_pdf
from detection.move_networks import MoveModels
from detection.planning import MoveNoise

RewardLikelihood = Literal["split", "gaussian"]
"""How a belief update reads the episodic reward u (`OfflineModels.reward_log_likelihood`)."""
REWARD_LIKELIHOODS: tuple[str, ...] = get_args(RewardLikelihood)


def check_reward_likelihood(kind: str) -> None:
    """A clear ValueError for a reward likelihood that is not one of `REWARD_LIKELIHOODS`."""
    if kind not in REWARD_LIKELIHOODS:
        raise ValueError(f"unknown reward likelihood {kind!r}; known: "
                         f"{', '.join(REWARD_LIKELIHOODS)}")


@dataclass(frozen=True)
class SignalModel:
    """Gaussians N(mean[tau, pi], std[tau, pi]^2) of one episodic signal.

    Rows are the opponent types tau (the predators' policies), columns the response policies pi.
    A third axis, when present, is the opponent model x that measured the signal
    (Omega(W | tau, pi, x) for every x of the library, not only the one paired with pi): the
    signal is then one value per x, independent given (tau, pi), and their log-likelihoods add.
    """

    mean: np.ndarray
    std: np.ndarray

    def __post_init__(self) -> None:
        mean, std = np.asarray(self.mean, dtype=np.float64), np.asarray(self.std, dtype=np.float64)
        if mean.shape != std.shape or mean.ndim not in (2, 3):
            raise ValueError(f"mean and std must be equal (n_tau, n_pi[, n_x]) arrays: "
                             f"{mean.shape}, {std.shape}")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "std", std)

    def log_likelihood(self, value: float | np.ndarray, policy: int) -> np.ndarray:
        """(n_tau,) log N(value; mean[tau, policy], std[tau, policy]^2) for every tau; with the
        x axis, `value` holds one signal per x and the result is the sum over x."""
        log_p = log_pdf(value, self.mean[:, policy], self.std[:, policy])
        return log_p if self.mean.ndim == 2 else log_p.sum(axis=1)

    def to_dict(self) -> dict[str, list]:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, data: dict[str, list]) -> SignalModel:
        return cls(np.array(data["mean"]), np.array(data["std"]))


@dataclass(frozen=True)
class OfflineModels:
    """The performance model P(U | tau, pi), the reconstruction accuracy model
    Omega(W | tau, pi, x) and the planning similarity model Theta(Q | tau, pi, x)."""

    performance: SignalModel
    accuracy: SignalModel
    similarity: SignalModel
    library_accuracy: SignalModel
    """Omega over every opponent model x: (n_tau, n_pi, n_x); `accuracy` is its x = pi slice."""
    win_rate: np.ndarray
    """(n_tau, n_pi) fraction of offline episodes in which the prey was never caught."""
    u_max: float
    """The largest episodic reward (every step uncaught), the upper end of BPR-EI's integral."""
    win_probability: np.ndarray
    """(n_tau, n_pi) P(never caught | tau, pi) by the rule of succession, (wins + 1) / (K + 2):
    never 0 or 1, so one surprising episode cannot rule a type out."""
    caught_reward: SignalModel
    """Gaussians of u over the offline episodes in which the prey was caught."""
    move_noise: MoveNoise | None = None
    """How far a seen predator move lands from the synced planning world's prediction
    (`detection.planning`); None in a library fitted before it existed."""
    move_models: MoveModels | None = None
    """P_tau(a | o) of a seen predator's move (`detection.move_networks`), scored in the synced
    planning world; None in a library fitted before they existed."""
    unseen_probability: np.ndarray | None = None
    """(n_tau, n_pi) P(the prey sees no predator move in an episode | tau, pi) by the rule of
    succession, (episodes without one + 1) / (K + 2) (the novelty test's evidence,
    `detection.novelty.saw_any_log_likelihoods`); None in a library fitted before it existed."""

    def reward_log_likelihood(self, reward: float, caught: bool, policy: int,
                              kind: RewardLikelihood = "split") -> np.ndarray:
        """(n_tau,) log-likelihood of one episode's reward u under every type, after playing
        `policy`.

        "gaussian" is the paper's performance model, log N(u; mu[tau, pi], sigma[tau, pi]^2).
        "split" reads u as the two things it is. With the shipped library the prey is never
        caught in most episodes of every pair, and then u is exactly U_max whatever the type;
        a Gaussian density at U_max would instead favour the type whose Gaussian is narrowest,
        the played response's own, and keep the belief where it is. So:
            log P(u | tau, pi) = log p_win(tau, pi)                        if never caught,
                                 log(1 - p_win) + log N(u; mu_c, sigma_c^2)  otherwise,
        with p_win = `win_probability` and (mu_c, sigma_c) = `caught_reward`.
        """
        if kind == "gaussian":
            return self.performance.log_likelihood(reward, policy)
        if kind != "split":
            check_reward_likelihood(kind)
        p_win = self.win_probability[:, policy]
        if not caught:
            return np.log(p_win)
        return np.log1p(-p_win) + self.caught_reward.log_likelihood(reward, policy)

    def to_dict(self) -> dict[str, object]:
        return {"performance": self.performance.to_dict(), "accuracy": self.accuracy.to_dict(),
                "similarity": self.similarity.to_dict(),
                "library_accuracy": self.library_accuracy.to_dict(),
                "win_rate": self.win_rate.tolist(), "u_max": self.u_max,
                "win_probability": self.win_probability.tolist(),
                "caught_reward": self.caught_reward.to_dict(),
                **({} if self.move_noise is None else {"move_noise": self.move_noise.to_dict()}),
                **({} if self.move_models is None
                   else {"move_models": self.move_models.to_dict()}),
                **({} if self.unseen_probability is None
                   else {"unseen_probability": self.unseen_probability.tolist()})}

    @classmethod
    def from_dict(cls, data: dict) -> OfflineModels:
        return cls(SignalModel.from_dict(data["performance"]),
                   SignalModel.from_dict(data["accuracy"]),
                   SignalModel.from_dict(data["similarity"]),
                   SignalModel.from_dict(data["library_accuracy"]), np.array(data["win_rate"]),
                   float(data["u_max"]), np.array(data["win_probability"]),
                   SignalModel.from_dict(data["caught_reward"]),
                   MoveNoise.from_dict(data["move_noise"]) if "move_noise" in data else None,
                   MoveModels.from_dict(data["move_models"]) if "move_models" in data else None,
                   (np.array(data["unseen_probability"]) if "unseen_probability" in data
                    else None))
