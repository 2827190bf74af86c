"""The main job from Python: the paper's experiment on the shipped trained library.

    python examples/quickstart.py                  # 10 runs at interval 10, every detector
    python examples/quickstart.py --runs 1 --episodes 10
"""

from __future__ import annotations

import argparse

import bayeslab


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    library = bayeslab.load_library()
    config = bayeslab.ExperimentConfig(runs=args.runs, intervals=(10,), episodes=args.episodes,
                                       seed=args.seed)
    results = bayeslab.run_experiment(library, config, progress=True)
    print(f"{'detector':>20}  detection  accumulated reward")
    for name, row in results.results["10"].items():
        print(f"{name:>20}  {row['detection_accuracy']['mean']:9.3f}  "
              f"{row['accumulated_reward']['mean']:18.1f}")


if __name__ == "__main__":
    main()
