"""The offline models of Algorithm 1 as arrays: one Gaussian per (tau, pi) for each signal."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from detection.gaussian import log_pdf


@dataclass(frozen=True)
class SignalModel:
    """Gaussians N(mean[tau, pi], std[tau, pi]^2) of one episodic signal.

    Rows are the opponent types tau (the predators' policies), columns the response policies pi.
    """

    mean: np.ndarray
    std: np.ndarray

    def __post_init__(self) -> None:
        mean, std = np.asarray(self.mean, dtype=np.float64), np.asarray(self.std, dtype=np.float64)
        if mean.shape != std.shape or mean.ndim != 2:
            raise ValueError(f"mean and std must be equal (n_tau, n_pi) arrays: {mean.shape}, "
                             f"{std.shape}")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "std", std)

    def log_likelihood(self, value: float, policy: int) -> np.ndarray:
        """(n_tau,) log N(value; mean[tau, policy], std[tau, policy]^2) for every tau."""
        return log_pdf(value, self.mean[:, policy], self.std[:, policy])

    def to_dict(self) -> dict[str, list[list[float]]]:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, data: dict[str, list[list[float]]]) -> SignalModel:
        return cls(np.array(data["mean"]), np.array(data["std"]))


@dataclass(frozen=True)
class OfflineModels:
    """The performance model P(U | tau, pi), the reconstruction accuracy model
    Omega(W | tau, pi, x) and the planning similarity model Theta(Q | tau, pi, x)."""

    performance: SignalModel
    accuracy: SignalModel
    similarity: SignalModel
    win_rate: np.ndarray
    """(n_tau, n_pi) fraction of offline episodes in which the prey was never caught."""
    u_max: float
    """The largest episodic reward (every step uncaught), the upper end of BPR-EI's integral."""

    def to_dict(self) -> dict[str, object]:
        return {"performance": self.performance.to_dict(), "accuracy": self.accuracy.to_dict(),
                "similarity": self.similarity.to_dict(), "win_rate": self.win_rate.tolist(),
                "u_max": self.u_max}

    @classmethod
    def from_dict(cls, data: dict) -> OfflineModels:
        return cls(SignalModel.from_dict(data["performance"]),
                   SignalModel.from_dict(data["accuracy"]),
                   SignalModel.from_dict(data["similarity"]), np.array(data["win_rate"]),
                   float(data["u_max"]))
