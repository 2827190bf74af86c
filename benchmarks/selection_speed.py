"""What one BPR-EI choice (`detection.selection.bpr_pi`) costs, against a plain one.

The reference is `detection.references.reference_bpr_pi`, which takes erfc through
np.vectorize and evaluates all three tails of every (tau, pi) pair. Both run on the shipped
library's performance models (4 types x 4 policies, U_max = its largest reward) and on beliefs
drawn at random, in the same run; the choices and scores are checked to be equal first. A
detector asked alone chooses so; the built-in detectors' batch kernels choose on rows
(`bpr_pi_choices`).

Usage:
    .venv/bin/python benchmarks/selection_speed.py [--calls 20000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from detection.belief import belief_probs
from detection.offline import load_offline
from detection.references import reference_bpr_pi
from detection.selection import bpr_pi
from learning.library import DEFAULT_LIBRARY, load_library


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY))
    args = parser.parse_args()
    models, _ = load_offline(load_library(args.library))
    p, u_max = models.performance, models.u_max
    rng = np.random.default_rng(0)
    beliefs = [belief_probs(b) for b in rng.normal(0, 3, (args.calls, p.mean.shape[0]))]
    for b in beliefs[:1000]:
        fast, ref = bpr_pi(b, p.mean, p.std, u_max), reference_bpr_pi(b, p.mean, p.std, u_max)
        if fast[0] != ref[0] or fast[1].tobytes() != ref[1].tobytes():
            raise SystemExit("bpr_pi differs from the reference")

    def per_call(rule) -> float:
        best = np.inf
        for _ in range(args.repeat):
            start = time.perf_counter()
            for b in beliefs:
                rule(b, p.mean, p.std, u_max)
            best = min(best, (time.perf_counter() - start) / len(beliefs))
        return best

    ref_s, fast_s = per_call(reference_bpr_pi), per_call(bpr_pi)
    print(f"bpr_pi, {p.mean.shape} models, U_max {u_max:g}, best of {args.repeat} x "
          f"{args.calls} calls: reference {ref_s * 1e6:.1f} us a call, bpr_pi "
          f"{fast_s * 1e6:.1f} us; reference / bpr_pi {ref_s / fast_s:.2f} (same choices and "
          "scores)")


if __name__ == "__main__":
    main()
