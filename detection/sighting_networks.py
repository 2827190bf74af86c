"""Deep BPR+'s opponent models rho_tau(a | o), learned from what the prey sees of the predators.

One small network per predator policy tau maps a sighted predator (its position and its offset to
the prey, both from the prey's own observation) to its move, as inferred from two consecutive
sightings (`detection.rollouts.sightings`). Trained offline on every library policy's episodes
against tau, through the same vision mask as online: never on the global state.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from learning.networks import pad_rows, run_layers
from sim.actions import N_ACTIONS

MAX_FACTORS = 10.0
"""Deep BPR+'s episode log-likelihood is tempered to at most this many sightings' worth: the
three predators' moves and consecutive steps are strongly correlated, and an untempered sum of
~100 factors would make L_t a hard vote."""


def _network(inputs: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inputs, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(),
                         nn.Linear(hidden, N_ACTIONS))


class SightingModels:
    """rho_tau for every tau; `log_likelihood` gives Deep BPR+'s tempered l_t.

    Args:
        n_types: number of predator policies.
        scale: divides the features (the arena's half size, m).
        hidden: width of the hidden layers.
        seed: seed of the initial weights (the global torch generator is left untouched).
    """

    inputs: ClassVar[int] = 4
    """Features per sighting."""

    def __init__(self, n_types: int, scale: float, hidden: int = 32, *, seed: int = 0) -> None:
        self.scale = scale
        self.hidden = hidden
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.networks = [_network(self.inputs, hidden) for _ in range(n_types)]

    def fit(
        self, features: list[np.ndarray], actions: list[np.ndarray], *, epochs: int = 300,
        lr: float = 3e-3,
    ) -> list[float]:
        """Train rho_tau on the sightings against tau (full-batch Adam, deterministic);
        returns the final cross-entropy per tau."""
        losses = []
        for tau, net in enumerate(self.networks):
            x = torch.as_tensor(features[tau] / self.scale, dtype=torch.float32)
            y = torch.as_tensor(actions[tau], dtype=torch.int64)
            optimiser = torch.optim.Adam(net.parameters(), lr=lr)
            for _ in range(epochs):
                loss = F.cross_entropy(net(x), y)
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
            losses.append(float(loss.detach()))
        return losses

    @torch.no_grad()
    def log_probs(self, features: np.ndarray) -> np.ndarray:
        """(n_types, M, 5) log rho_tau(. | o_m) of M sightings under every tau."""
        x = pad_rows(torch.as_tensor(features / self.scale, dtype=torch.float32))
        return np.stack([F.log_softmax(run_layers(net, x), -1).numpy()[:len(features)]
                         for net in self.networks])

    def log_likelihoods(
        self, worlds: np.ndarray, features: np.ndarray, actions: np.ndarray, n_worlds: int
    ) -> np.ndarray:
        """(n_worlds, n_types) Deep BPR+'s l_t of every world's episode:
        min(1, MAX_FACTORS / M) * sum_m log rho_tau(a_m | o_m) over its M sightings (zeros for
        a world with none), from one forward pass over all sightings.

        Args:
            worlds: (S,) the world of each sighting.
            features: (S, 4) and actions (S,): the sightings (`detection.rollouts.sightings`).
            n_worlds: number of worlds.
        """
        total = np.zeros((n_worlds, len(self.networks)))
        if len(actions):
            logp = self.log_probs(features)[:, np.arange(len(actions)), actions]  # (n_types, S)
            np.add.at(total, worlds, logp.T)
        counts = np.bincount(worlds, minlength=n_worlds)
        return total * np.minimum(1.0, MAX_FACTORS / np.maximum(counts, 1))[:, None]

    def to_dict(self) -> dict[str, object]:
        return {"scale": self.scale, "hidden": self.hidden,
                "weights": [{k: v.tolist() for k, v in net.state_dict().items()}
                            for net in self.networks]}

    @classmethod
    def from_dict(cls, data: dict) -> SightingModels:
        models = cls(len(data["weights"]), float(data["scale"]), int(data["hidden"]))
        for net, weights in zip(models.networks, data["weights"], strict=True):
            net.load_state_dict({k: torch.tensor(v) for k, v in weights.items()})
        return models
