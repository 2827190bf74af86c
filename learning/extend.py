"""A new response from the old ones: extend a library with a pair for an opponent it never met.

The paper's future work (its third limitation): a prey that meets a new opponent should learn a
response "by efficiently extracting available knowledge from the learned policies". BPR+ and
Deep BPR+ learn the new policy from scratch once they detect a new opponent; here the new pair
(pi, x) is warm-started from the library pair that already does best against the newcomer:

1. every pair of the library plays `warm_episodes` episodes against the new opponent (seeds of
   `learning.evaluate.evaluation_seeds`); the pair with the best mean reward is the start
   (its standard error is reported beside it);
2. the new pair trains as `bayeslab train` trains (same hyper-parameters as the library's
   pairs, same seeds for the new opponent) but starts from the chosen pair as
   `ExtendConfig.warm` says (`learning.train.WarmStart`): "copy", its weights, policy
   and opponent model both, with fresh optimisers; or "kickstart" (Schmitt et al. 2018), a
   fresh policy taught by the chosen one through a distillation term that decays to 0, the
   opponent model from its weights;
3. the bigger library is returned without offline models: fit them with
   `detection.offline.fit_offline` (`bayeslab extend` does).

Optionally a cold start (the seeded initialisation of `train`) trains beside it, for the
comparison: world steps until the mean episodic reward first reaches 9, and both curves.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from learning.config import TrainConfig
from learning.evaluate import episode_returns
from learning.infra.processes import worker_pool
from learning.library import Library, TrainedPair
from learning.train import WarmStart, check_checkpoints, train
from sim.plugins import load_plugins


@dataclass(frozen=True)
class ExtendConfig:
    """What `extend_library` does."""

    opponent: str
    """The new opponent (a registered policy the library holds no pair for)."""
    total_timesteps: int | None = None
    """World steps of the new pair's training; default the library pairs' own."""
    warm_episodes: int = 4096
    """Episodes each library pair plays against the new opponent to choose the warm start.
    The rewards are heavy-tailed (most episodes earn the 10 of an uncaught prey, a catch can
    cost hundreds), so the means need many: against `chaser`, 256 episodes gave standard
    errors of 0.6-1.1 and chose `clockwise` (7.05 against `vertical`'s 6.31); 4096 give
    0.19-0.27 and rank `vertical` first (6.30 against 6.14)."""
    seed: int = 0
    """Seed of those episodes (`evaluation_seeds`)."""
    cold: bool = False
    """Also train a cold start beside the warm one, for the comparison."""
    warm: WarmStart = field(default_factory=WarmStart)
    """How the new pair begins from the chosen one (`learning.train.WarmStart`): "copy", its
    weights (the default), or "kickstart", Kickstarting (Schmitt et al. 2018)."""
    train_seed: int | None = None
    """Run seed of the new pair's training (`TrainConfig.seed`; the cold start's too); default
    the library pairs' own."""


def warm_start_scores(library: Library, opponent: str, *, episodes: int = 4096,
                      seed: int = 0) -> dict[str, tuple[float, float]]:
    """{pair: (mean episodic reward of its policy against `opponent`, its standard error
    s / sqrt(n))} over the same n = `episodes` episodes (at least 2)."""
    if episodes < 2:
        raise ValueError(f"a standard error needs at least 2 episodes, got {episodes}")
    scores = {}
    for name, pair in library.pairs.items():
        r = episode_returns(pair.agent(), opponent, episodes=episodes, seed=seed,
                            world=library.world)
        scores[name] = float(r.mean()), float(r.std(ddof=1) / np.sqrt(len(r)))
    return scores


def _train_worker(config: TrainConfig, library: Library, start: str | None,
                  checkpoint: str | None, plugins: tuple[str, ...],
                  warm: WarmStart) -> TrainedPair:
    load_plugins(plugins)  # a spawned process knows the built-in opponents only
    return train(config, world=library.world, checkpoint=checkpoint, progress=False,
                 start=None if start is None else library[start], warm=warm)


def extend_library(
    library: Library,
    config: ExtendConfig,
    *,
    checkpoint_dir: str | os.PathLike[str] | None = None,
    workers: int = 1,
    plugins: Sequence[str] = (),
) -> tuple[Library, dict[str, Any]]:
    """A library with one more pair, for `config.opponent`, warm-started (see the module).

    Returns:
        The bigger library (without offline models; not yet saved) and a JSON-ready report: the
        warm-start scores and choice, and per run ("warm", and "cold" if asked) the world steps
        to a mean reward of 9 (`learning.train.steps_to_reach`), the final mean reward and the
        learning curve.

    Raises:
        ValueError: the library already holds a pair for the opponent, or has none to start
            from.
    """
    name = config.opponent
    warm = config.warm
    if name in library.pairs:
        raise ValueError(f"the library already holds a pair for {name!r}")
    if not library.pairs:
        raise ValueError("the library holds no pair to start from")
    base = next(iter(library.pairs.values())).config
    train_config = replace(base, opponent=name)
    if config.total_timesteps is not None:
        train_config = replace(train_config, total_timesteps=config.total_timesteps)
    if config.train_seed is not None:
        train_config = replace(train_config, seed=config.train_seed)
    folder = None if checkpoint_dir is None else Path(checkpoint_dir)
    checkpoints = {run: None if folder is None else str(folder / f"{name}.{run}.pt")
                   for run in ("warm", *(("cold",) if config.cold else ()))}
    check_checkpoints([train_config] * len(checkpoints), list(checkpoints.values()),
                      library.world)  # before the warm start's episodes
    scored = warm_start_scores(library, name, episodes=config.warm_episodes, seed=config.seed)
    scores = {k: mean for k, (mean, _) in scored.items()}
    start = max(scores, key=scores.get)
    runs = {"warm": start, **({"cold": None} if config.cold else {})}
    jobs = [(train_config, library, s, checkpoints[run], tuple(plugins), warm)
            for run, s in runs.items()]
    if workers <= 1:
        pairs = [_train_worker(*job) for job in jobs]
    else:
        with worker_pool(min(workers, len(jobs))) as pool:
            pairs = [f.result() for f in [pool.submit(_train_worker, *job) for job in jobs]]
    trained = dict(zip(runs, pairs, strict=True))
    bigger = Library({**library.pairs, name: trained["warm"]}, library.world,
                     {k: v for k, v in library.extras.items() if k != "offline"})
    report = {
        "opponent": name, "warm_start": start, "warm_start_method": warm.to_dict(),
        "warm_start_scores": scores,
        "warm_start_errors": {k: error for k, (_, error) in scored.items()},
        "warm_episodes": config.warm_episodes,
        "seed": config.seed, "train_seed": train_config.seed,
        "total_timesteps": train_config.total_timesteps,
        "runs": {run: run_record(pair.training) for run, pair in trained.items()},
    }
    bigger.extras["extend"] = [*library.extras.get("extend", []),
                               {k: v for k, v in report.items() if k != "runs"}]
    return bigger, report


def run_record(summary: dict[str, Any]) -> dict[str, Any]:
    """A run of the report ("warm" or "cold"), from its `Trainer.summary()`: the world steps
    to a mean reward of 9, the final mean reward and the learning curve."""
    return {key: summary[key] for key in ("steps_to_9", "final_mean_return", "curve")}


def speedup(report: dict[str, Any]) -> float | None:
    """Cold steps to 9 over warm steps to 9 (None without both)."""
    runs = report["runs"]
    warm = runs.get("warm", {}).get("steps_to_9")
    cold = runs.get("cold", {}).get("steps_to_9")
    return None if not warm or not cold else cold / warm
