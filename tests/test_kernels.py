"""The runner's batch kernels give every detector the bits of its plain methods."""

import numpy as np

from detection.detectors import DETECTORS, BayesLab, StepDetector, make_detector
from detection.kernels import KERNELS, DetectorBatch
from detection.signals import MoveEvidence
from tests.test_detectors import _signals, models  # noqa: F401  (the fixture)
from tests.test_step_level import _with_noise

EPISODE_LEVEL = sorted(name for name, cls in DETECTORS.items()
                       if cls in KERNELS and not issubclass(cls, StepDetector))


def test_detectors_of_a_class_asked_together_get_the_bits_each_gets_alone(models):  # noqa: F811
    """Every episode-level class with a kernel, six detectors at once against the same six
    asked one by one, over episodes against switching types: the same choices, beliefs and
    flags, bit for bit."""
    assert {"bayes-lab", "bayes-lab-sync", "deep-bpr-plus", "ideal-observer"} <= {
        *EPISODE_LEVEL}
    rng = np.random.default_rng(8)
    offline = _with_noise(models)
    for name in EPISODE_LEVEL:
        together = DetectorBatch([make_detector(name, offline) for _ in range(6)])
        alone = [make_detector(name, offline) for _ in range(6)]
        for e in range(30):
            chosen = together.choices().tolist()
            assert chosen == [d.choose() for d in alone]
            signals = []
            for policy in chosen:
                base = _signals(offline, (e // 5) % 4, policy, rng)
                moves = MoveEvidence(rng.normal(-5.0, 3.0, 4), float(rng.normal(-5.0, 3.0)),
                                     seen=int(rng.integers(3)))
                signals.append(type(base)(**{**base.__dict__, "moves": moves, "ideal": moves,
                                             "sightings": rng.normal(-2.0, 2.0, 4)}))
            together.update(signals)
            for d, episode in zip(alone, signals, strict=True):
                d.update(episode)
            assert together.beliefs().tobytes() == np.array([d.belief() for d in alone]).tobytes()
            assert together.novel().tolist() == [d.novel() for d in alone]


def test_a_subclass_of_a_built_in_class_is_asked_by_its_own_methods(models):  # noqa: F811
    """A kernel serves its exact class only: a subclass's override is what it plays."""

    class Stubborn(BayesLab):
        name = "stubborn"

        def choose(self) -> int:
            return 3

    batch = DetectorBatch([make_detector("bayes-lab", models), Stubborn(models)])
    assert Stubborn not in KERNELS and batch.choices()[1] == 3
