"""A detector of your own: Bayes-Lab (A)'s Omega with forgetting.

Instead of Bayes-Lab (A)'s belief floor, the log belief decays by `decay` before each update,
so old evidence fades geometrically and a switch is followed faster. Play it beside the paper's
detectors with::

    bayeslab evaluate --plugin examples/custom_detector.py \
        --detectors forgetful-omega bayes-lab-a --out runs/forgetful
"""

from __future__ import annotations

import numpy as np

import bayeslab
from detection.belief import belief_probs, uniform_log_belief


@bayeslab.register
class ForgetfulOmega(bayeslab.Detector):
    """log beta <- decay * log beta + log Omega(w | tau, pi); plays the argmax's response."""

    name = "forgetful-omega"
    needs = frozenset({"accuracy"})
    decay = 0.5

    def reset(self) -> None:
        self._log_belief = uniform_log_belief(self.n_types)

    def belief(self) -> np.ndarray:
        return belief_probs(self._log_belief)

    def choose(self) -> int:
        return int(np.argmax(self._log_belief))

    def update(self, signals: bayeslab.EpisodeSignals) -> None:
        omega = self.models.accuracy.log_likelihood(signals.accuracy, signals.policy)
        self._log_belief = self.decay * self._log_belief + omega
