"""A test detector whose numbers are known by hand: it always believes tau_1 and plays pi_1."""

from __future__ import annotations

import numpy as np

from detection.detectors import Detector, register
from detection.signals import EpisodeSignals


@register
class FirstType(Detector):
    name = "first-type"

    def reset(self) -> None:
        """Nothing to forget."""

    def belief(self) -> np.ndarray:
        return np.eye(self.n_types)[0]

    def choose(self) -> int:
        return 0

    def update(self, signals: EpisodeSignals) -> None:
        """Learns nothing."""
