"""The synced planning world's opponent models: P_tau(a | o), a seen predator's move given where
the prey sees it.

One small network per predator policy tau maps the offset from a predator the prey sees to the
prey (from the prey's own observation o_t) to the probabilities of its five moves. Fitted by
`bayeslab offline` on the offline episodes against tau, on the predators the prey saw in o_t
and o_{t+1}, with their true moves as labels (known offline, as `fit_move_noise` knows them);
online they read nothing but o_t. Unlike Deep BPR+'s rho_tau (`detection.sighting_networks`),
whose labels are moves read off displacements (a move blocked by a body reads as another),
these learn the move the predator chose, which is what the planning world's f_k(a) scores.
"""

from __future__ import annotations

import numpy as np

from detection.sighting_networks import SightingModels
from sim.actions import N_ACTIONS
from sim.scenario import PREY_POSITION, predator_positions

HIDDEN = 64
"""Width of the hidden layers."""

EPOCHS = 600
"""Full-batch Adam steps per tau. On 40 offline episodes a pair (seed 0) and 25 held out
(seed 42, the seed this was tuned on), 64 units and 600 steps gave a median steps-to-switch of
40 (and 37 for the exact scripted policies), 128 units and 1500 steps 39."""

LEARNING_RATE = 0.01
"""Adam's step size. At 3e-3 (Deep BPR+'s, `SightingModels.fit`) 600 steps left the models
short of their optimum: on the shipped library's offline episodes (100 a pair, seed 0) and 25
held out a pair (seed 42), the mean log-probability of a seen predator's true move was -0.392
at 3e-3, -0.367 at 0.01 and -0.360 at 0.01 with 2000 steps (exact scripted policies -0.350; a
uniform 0.01 mixed in, as online). The median switch latency of `bayes-lab-sync-step` at
interval 10 (seed 42, 100 runs) went from 53 steps at 3e-3 to 49 at 0.01, with 600 steps or
2000 (the step-level ideal observer: 46)."""


def offsets(obs: np.ndarray) -> np.ndarray:
    """(..., 3, 2) the prey's position minus each predator's, from (..., 14) observations (a
    masked predator's row is meaningless)."""
    obs = np.asarray(obs)
    return obs[..., None, PREY_POSITION] - predator_positions(obs)


class MoveModels(SightingModels):
    """P_tau(a | o) for every tau, from the offset to the prey of every predator in o.

    Args:
        n_types: number of predator policies.
        scale: divides the offsets (the arena's half size, m).
        hidden: width of the hidden layers.
        seed: seed of the initial weights (the global torch generator is left untouched).
    """

    inputs = 2

    def __init__(self, n_types: int, scale: float, hidden: int = HIDDEN, *,
                 seed: int = 0) -> None:
        super().__init__(n_types, scale, hidden, seed=seed)

    def move_probabilities(self, obs: np.ndarray, where: np.ndarray | None = None) -> np.ndarray:
        """(n_types, ..., 3, 5) float64 P_tau(a | o) of every predator's move, from (..., 14)
        observations (as `detection.ideal.move_probabilities` gives the scripted ones); only
        of the predators `where` (..., 3) says if given (the others' read 1/5: a move nobody
        scores), each with the bits it has among all (a row's bits do not depend on its
        batch, `learning.networks.MIN_ROWS`)."""
        x = offsets(obs)
        out = np.full((len(self.networks), *x.shape[:-1], N_ACTIONS), 1.0 / N_ACTIONS)
        asked = (np.ones(x.shape[:-1], dtype=bool) if where is None
                 else np.asarray(where, dtype=bool))
        if asked.any():
            out[:, asked] = np.exp(self.log_probs(x[asked].astype(np.float32)).astype(np.float64))
        return out


def fit_move_models(obs: list[np.ndarray], seen: list[np.ndarray], true_actions: list[np.ndarray],
                    scale: float, *, seed: int) -> tuple[MoveModels, list[float]]:
    """Fit `MoveModels` to offline episodes, one list entry per tau.

    Args:
        obs: (T, N, 14) observations o_0..o_{T-1} of the episodes against tau.
        seen: (T, N, 3) bool, the predator was seen in o_t and o_{t+1} (`seen_moves`).
        true_actions: (T, N, 3) the predators' real moves.
        scale: the arena's half size (m).
        seed: seed of the initial weights.

    Returns:
        The models and the final cross-entropy per tau.
    """
    models = MoveModels(len(obs), scale, seed=seed)
    losses = models.fit([offsets(o)[s].astype(np.float32) for o, s in zip(obs, seen, strict=True)],
                        [a[s] for a, s in zip(true_actions, seen, strict=True)], epochs=EPOCHS,
                        lr=LEARNING_RATE)
    return models, losses
