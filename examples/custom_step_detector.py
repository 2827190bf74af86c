"""A step-level detector of your own: the seen moves with forgetting, at every step.

Each step's seen predator moves, scored in the synced planning world under every type's move
model (the `moves` signal), are added to a log belief that decays by `decay` first; the
response that acts at every step is the argmax's. It plays step by step beside the paper's
detectors with::

    bayeslab evaluate --plugin examples/custom_step_detector.py \
        --detectors forgetful-moves bayes-lab-sync-step --out runs/forgetful-moves
"""

from __future__ import annotations

import numpy as np

import bayeslab
from detection.belief import belief_probs, uniform_log_belief


@bayeslab.register
class ForgetfulMoves(bayeslab.StepDetector):
    """log beta <- decay * log beta + sum_m log P_tau(y_m) after every step; plays the
    argmax's response."""

    name = "forgetful-moves"
    needs = frozenset({"moves"})
    decay = 0.98

    def reset(self) -> None:
        self.log_belief = uniform_log_belief(self.n_types)

    def belief(self) -> np.ndarray:
        return belief_probs(self.log_belief)

    def choose(self) -> int:
        return self.choose_step()

    def choose_step(self) -> int:
        return int(np.argmax(self.log_belief))

    def update_step(self, signals: bayeslab.StepSignals) -> None:
        self.log_belief = self.decay * self.log_belief + signals.moves.log_likelihood

    def update(self, signals: bayeslab.EpisodeSignals) -> None:
        """The episode's end adds nothing: every step has been read."""
