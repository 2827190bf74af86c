"""The `bayeslab` command: parses arguments into the packages' configs and calls them."""

from __future__ import annotations

import argparse
import json
import os
import sys
from contextlib import ExitStack, nullcontext
from pathlib import Path
from typing import NoReturn

import numpy as np

DESCRIPTION = """\
Bayes-Lab: a prey that tells which policy the predators play from its own senses, and
plays the response policy to it. `demo` rolls the world out; `train` trains the library of
response policies and opponent models; `offline` fits the detectors' models to a library
(Algorithm 1); `evaluate` runs the paper's experiment (Algorithm 2: every detector, switching
predators) on the shipped library or yours; `extend` adds a pair for an opponent the library
never met; `record` and `replay` write and show rerun
recordings. `bayeslab COMMAND --help` says what each takes."""

EVALUATE_OUTPUTS = ("results.json", "table1.md", "runs.csv", "provenance.json", "figure*.png")
OFFLINE_OUTPUTS = ("offline.json", "provenance.json", "figure*.png", "reward_matrix.png")
"""What `evaluate` and `offline` write into --out (globs): a folder holds one run's outputs."""


def _progress(args: argparse.Namespace) -> bool:
    """Progress bars only for a person watching: not with --quiet, nor when stderr is a file
    or a pipe (a log would fill with carriage returns and cursor codes)."""
    return not args.quiet and sys.stderr.isatty()


def _load_library(path: str | None):
    import torch

    from learning.library import DEFAULT_LIBRARY, load_library

    torch.set_num_threads(1)  # results must not depend on the machine's cores
    where = Path(path) if path else DEFAULT_LIBRARY
    if not where.exists():
        raise FileNotFoundError(f"no policy library at {where}")
    return where, load_library(where)


def _offline(args: argparse.Namespace) -> int:
    """Algorithm 1 on a library: cross-play, the Gaussians, Figures 4-7."""
    import time

    from detection.offline import OfflineConfig, fit_offline
    from learning.files import atomic_write, check_output_folder, folder_lock, publish_outputs
    from learning.provenance import provenance
    from viz import figures
    from viz.cli import load_opponent_plugins

    where, library = _load_library(args.library)
    load_opponent_plugins(args, *library.names)
    args.locks.enter_context(folder_lock(args.out))
    out = check_output_folder(args.out, OFFLINE_OUTPUTS, overwrite=args.overwrite,
                              command="offline")
    start = time.perf_counter()
    entry = fit_offline(library, OfflineConfig(episodes=args.episodes, seed=args.seed),
                        progress=_progress(args))
    if args.library:
        library.save(where)
    models = entry["models"]
    perf_mean, perf_std = np.array(models["performance"]["mean"]), np.array(
        models["performance"]["std"])
    diag_accuracy = np.diag(np.array(models["accuracy"]["mean"]))
    report = {
        "library": str(where), "episodes": args.episodes, "seed": args.seed,
        "opponents": library.names,
        "reward": {"mean": perf_mean.tolist(), "std": perf_std.tolist(),
                   "rows": "tau (predators)", "columns": "pi (prey policy)"},
        "reconstruction_accuracy": dict(zip(library.names, diag_accuracy.tolist(), strict=True)),
        "win_rate": models["win_rate"],
        "win_probability": models["win_probability"],
        "caught_reward": models["caught_reward"],
        "std_floors": entry["std_floors"],
    }
    wall = time.perf_counter() - start

    names = library.names

    def write(folder: Path) -> list[Path]:
        return [
            atomic_write(folder / "offline.json", json.dumps(report, indent=2)),
            atomic_write(folder / "provenance.json", json.dumps(
                provenance(library=where, wall_s=wall, processes=1, argv=args.argv), indent=2)),
            figures.reconstruction_bars(diag_accuracy, folder / "figure4.png", names),
            figures.gaussian_grid(models["performance"],
                                  "Figure 5: performance model P(U | tau, pi)",
                                  "episodic reward u", folder / "figure5.png", names),
            figures.gaussian_grid(models["accuracy"],
                                  "Figure 6: reconstruction accuracy model Omega", "accuracy w",
                                  folder / "figure6.png", names),
            figures.gaussian_grid(models["similarity"],
                                  "Figure 7: planning similarity model Theta",
                                  "observation MSE q (m^2)", folder / "figure7.png", names),
            figures.reward_matrix(perf_mean, perf_std, folder / "reward_matrix.png", names),
        ]

    written = publish_outputs(out, OFFLINE_OUTPUTS, write)
    print(f"mean episodic reward (rows tau_1..{len(library.names)}, columns "
          f"pi_1..{len(library.names)}):")
    for name, row in zip(library.names, perf_mean, strict=True):
        print(f"  {name:>16}: " + " ".join(f"{v:7.2f}" for v in row))
    print("reconstruction accuracy of x_i with pi_i against tau_i: "
          + ", ".join(f"{v:.3f}" for v in diag_accuracy))
    print(f"offline models stored in the library at {where}" if args.library else
          f"the shipped library at {where} is left as it is (give --library to store the "
          "models in a library)")
    print(f"wrote {out / 'offline.json'} and " + ", ".join(p.name for p in written[1:]))
    return 0


def _train(args: argparse.Namespace) -> int:
    """Train one pair (pi_i, x_i) per opponent and write a library; resumable."""
    from learning.cluster import check_ray
    from learning.config import TrainConfig
    from learning.files import folder_lock, remove_made
    from learning.library import check_library_target
    from learning.train import reusable, train_library
    from sim.opponents import OPPONENT_NAMES
    from viz.cli import load_opponent_plugins

    opponents = list(args.opponents)
    if args.ray is not None:
        if args.record:
            raise ValueError("--record needs one process: not with --ray")
        check_ray()
    plugins = load_opponent_plugins(args, *opponents)
    out = args.locks.enter_context(folder_lock(args.out))
    check_library_target(out, overwrite=args.overwrite)  # before hours of training, not after
    reuse = None
    if args.reuse:
        _, reuse = _load_library(args.reuse)
    checkpoints = out.with_name(out.name + ".checkpoints")  # survives an interruption
    checkpoints.mkdir(exist_ok=True)
    args.kept = f"the checkpoints are kept in {checkpoints}: rerun the same command to resume"
    config = TrainConfig(seed=args.seed)
    if args.steps is not None:
        config = TrainConfig(seed=args.seed, total_timesteps=args.steps)
    kept = [] if reuse is None else reusable(reuse, config, opponents)
    print(f"training {len(opponents) - len(kept)} pair(s) ("
          + ", ".join(n for n in opponents if n not in kept)
          + f"), {config.total_timesteps} steps each, seed {args.seed}"
          + (f"; reusing {', '.join(kept)} from {args.reuse} (trained with this config)"
             if kept else "")
          + f"; checkpoints in {checkpoints} (rerun the same command to resume)")
    import time

    observers, workers = [], args.workers
    if args.record:
        from viz.training_recording import TrainingRecorder

        observers, workers = [TrainingRecorder(args.record, every=args.record_every)], 1
        print(f"recording world 0's episode of every {args.record_every}th batch "
              "(one process: the recorder lives in it)")
    start = time.perf_counter()
    try:
        library = train_library(config, opponents=opponents, checkpoint_dir=checkpoints,
                                workers=workers, observers=observers, progress=_progress(args),
                                plugins=plugins, reuse=reuse, ray=args.ray)
    except BaseException:
        for observer in observers:
            observer.abort()
        raise
    from learning.provenance import provenance

    made = provenance(library=None, wall_s=time.perf_counter() - start, processes=workers,
                      argv=args.argv)
    for observer in observers:
        observer.send_provenance(made)
        print(f"recorded training episodes to {observer.close()}")
    library.extras["training"] = {
        "command": f"bayeslab train --out {args.out} --seed {args.seed}"
                   + ("" if args.steps is None else f" --steps {args.steps}")
                   + "".join(f" --opponent-plugin {p}" for p in plugins)
                   + ("" if opponents == list(OPPONENT_NAMES)
                      else " --opponents " + " ".join(opponents)),
        "seed": args.seed, "workers": workers, "opponents": opponents,
        "opponent_plugins": list(plugins), "reused": kept,
        "wall_s": round(time.perf_counter() - start, 1),
        "note": "wall time of this invocation (a resumed run counts only its last part)",
    }
    library.save(out)
    remove_made(checkpoints, [f"{name}.pt" for name in opponents if name not in kept])
    for name, pair in library.pairs.items():
        t = pair.training
        print(f"  {name:>16}: final mean return {t['final_mean_return']:.2f}, "
              f"{t['wall_s']:.0f} s")
    print(f"wrote the library to {out} ({library.extras['training']['wall_s']:.0f} s)")
    return 0


EXTEND_OUTPUTS = ("extend.json", "provenance.json", "learning_curves.png")


def _extend(args: argparse.Namespace) -> int:
    """A new pair for an opponent the library never met, warm-started from the best old one."""
    import time

    from detection.extend import ExtendConfig, extend_library, speedup
    from detection.offline import OfflineConfig
    from learning.files import (
        atomic_write,
        check_output_folder,
        folder_lock,
        publish_outputs,
        remove_made,
    )
    from learning.library import check_library_target
    from learning.provenance import provenance
    from learning.train import WarmStart
    from viz import figures
    from viz.cli import load_opponent_plugins

    # A bad warm start fails here, before anything is written.
    warm = WarmStart(args.warm_start, **{name: value for name, value in (
        ("kickstart_lambda", args.kickstart_lambda), ("kickstart_steps", args.kickstart_steps))
        if value is not None})
    where, library = _load_library(args.library)
    plugins = load_opponent_plugins(args, args.opponent)
    if args.opponent in library.pairs:
        raise ValueError(f"the library at {where} already holds a pair for {args.opponent!r}")
    if Path(args.report).resolve() == Path(args.out).resolve():
        raise ValueError("--report and --out must be two folders (saving the library replaces "
                         "its whole folder)")
    target = args.locks.enter_context(folder_lock(args.out))
    args.locks.enter_context(folder_lock(args.report))
    check_library_target(target, overwrite=args.overwrite)
    report_dir = check_output_folder(args.report, EXTEND_OUTPUTS, overwrite=args.overwrite,
                                     command="extend")
    checkpoints = target.with_name(target.name + ".checkpoints")
    checkpoints.mkdir(exist_ok=True)
    args.kept = f"the checkpoints are kept in {checkpoints}: rerun the same command to resume"
    config = ExtendConfig(opponent=args.opponent, total_timesteps=args.steps,
                          seed=args.seed, cold=args.cold,
                          offline=OfflineConfig(episodes=args.episodes, seed=args.seed),
                          warm=warm, train_seed=args.train_seed,
                          **({} if args.warm_episodes is None
                             else {"warm_episodes": args.warm_episodes}))
    print(f"extend {where} with a pair for {args.opponent} ({args.warm_start} warm start)"
          + (" (and a cold start beside it, for the comparison)" if args.cold else ""))
    start = time.perf_counter()
    bigger, report = extend_library(library, config, checkpoint_dir=checkpoints,
                                    workers=args.workers, plugins=plugins,
                                    progress=_progress(args))
    wall = time.perf_counter() - start
    bigger.save(target)
    remove_made(checkpoints, [f"{args.opponent}.{run}.pt" for run in report["runs"]])
    made = provenance(library=where, wall_s=wall, processes=args.workers, argv=args.argv)

    def write(folder: Path) -> list[Path]:
        return [atomic_write(folder / "extend.json", json.dumps(report, indent=1)),
                atomic_write(folder / "provenance.json", json.dumps(made, indent=2)),
                figures.learning_curves(report, folder / "learning_curves.png")]

    publish_outputs(report_dir, EXTEND_OUTPUTS, write)
    errors = report["warm_start_errors"]
    scores = ", ".join(f"{k} {v:.2f} +- {errors[k]:.2f}"
                       for k, v in report["warm_start_scores"].items())
    print(f"mean reward of the library's policies against {args.opponent}: {scores}; "
          f"warm start from {report['warm_start']}")
    for run, data in report["runs"].items():
        print(f"  {run}: {data['steps_to_9']} steps to a mean reward of 9, final mean "
              f"{data['final_mean_return']:.2f}")
    ratio = speedup(report)
    if ratio is not None:
        print(f"  the warm start reached 9 in 1/{ratio:.2f} of the cold start's steps")
    print(f"wrote the library to {target} ({wall:.0f} s) and {report_dir / 'extend.json'}, "
          f"provenance.json, learning_curves.png")
    return 0


WARM_START_CHOICES = ("copy", "kickstart")
"""`extend --warm-start` values: `learning.train.WARM_STARTS` (not imported, to keep torch out
of argument parsing)."""


def _nonnegative_float(text: str) -> float:
    """argparse type of a weight: a finite number of at least 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (np.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def _intervals(text: str) -> tuple[int, ...]:
    from viz.cli import positive_int

    intervals = tuple(positive_int(v) for v in text.split(","))
    twice = sorted({i for i in intervals if intervals.count(i) > 1})
    if twice:
        raise argparse.ArgumentTypeError(f"interval {twice[0]} is given twice")
    return intervals


def _evaluate(args: argparse.Namespace) -> int:
    """Algorithm 2: every detector at every interval; results.json, Table 1, Figures 8-12."""
    import time

    from detection.detectors import DETECTORS
    from detection.experiment import ExperimentConfig, blocks, check_opponents, run_experiment
    from detection.offline import load_offline
    from detection.report import run_rows, table1
    from detection.shards import ShardStore, auto_shard_runs, digest
    from learning.cluster import check_ray
    from learning.files import atomic_write, check_output_folder, folder_lock, publish_outputs
    from learning.processes import worker_pool
    from learning.provenance import provenance
    from sim.plugins import load_plugins
    from viz import figures
    from viz.cli import experiment_observers, load_opponent_plugins

    order = tuple(args.order.split(",")) if args.order else None
    novel = tuple(args.novel.split(",")) if args.novel else ()
    plugins = tuple(args.plugin)
    load_plugins(plugins)  # before the default below: every detector registered by then
    config = ExperimentConfig(runs=args.runs, intervals=args.intervals,
                              detectors=tuple(args.detectors or DETECTORS), seed=args.seed,
                              order=order, reward_likelihood=args.reward_likelihood,
                              plugins=plugins, opponent_plugins=tuple(args.opponent_plugin),
                              switch_steps=args.switch_steps, novel=novel,
                              episodes=args.episodes, segments=args.segments)
    where, library = _load_library(args.library)
    load_opponent_plugins(args, *library.names, *novel)
    check_opponents(library, config)
    try:
        load_offline(library)  # before any worker starts
    except ValueError as error:
        raise ValueError(f"{error} (`bayeslab offline --library {where} --out DIR`)") from None
    args.locks.enter_context(folder_lock(args.out))
    out = check_output_folder(args.out, EVALUATE_OUTPUTS, overwrite=args.overwrite,
                              command="evaluate")
    if args.ray is not None:
        if args.record:
            raise ValueError("--record needs one process: not with --ray")
        check_ray()
    store = None if args.record else ShardStore(
        out / "shards", digest(library, config), fresh=args.fresh,
        say=lambda line: print(line, file=sys.stderr))
    if store is not None:
        store.check()
    workers = 1 if args.record else args.workers  # the recorder lives in this process
    observers = experiment_observers(args, names=library.names, config=library.world)
    shard_runs = (config.runs if args.record  # the recorder plays each interval whole
                  else args.shard_runs or auto_shard_runs(config.runs, len(blocks(config)),
                                                          workers))
    # The shards' processes then draw the figures side by side.
    with (worker_pool(workers) if workers > 1 and args.ray is None else nullcontext()) as pool:
        start = time.perf_counter()
        try:
            results = run_experiment(library, config, workers=workers, observers=observers,
                                     progress=_progress(args), shard_runs=shard_runs,
                                     store=store, ray=args.ray, pool=pool)
        except BaseException:
            for observer in observers:
                observer.abort()
            raise
        wall = time.perf_counter() - start
        made = provenance(library=where, wall_s=wall, processes=workers, argv=args.argv)
        made["ray"] = args.ray  # None: local processes; "": a local Ray instance
        made["shards"] = {"runs": shard_runs, "reused": 0 if store is None else store.reused}
        for observer in observers:
            observer.send_provenance(made)
            print(f"recorded the first {args.record_runs} run(s) of every detector to "
                  f"{observer.close()}")
        runs = results.pop("runs")  # one row per run: runs.csv, not results.json
        table = table1(results)

        def write(folder: Path) -> list[Path]:
            return [atomic_write(folder / "results.json", json.dumps(results, indent=1)),
                    atomic_write(folder / "table1.md", table),
                    atomic_write(folder / "runs.csv", run_rows(runs)),
                    atomic_write(folder / "provenance.json", json.dumps(made, indent=2)),
                    *figures.online_figures(results, folder, runs=runs, pool=pool)]

        written = publish_outputs(out, EVALUATE_OUTPUTS, write)
    if store is not None:  # the run is whole: nothing left to resume
        store.clear()
        if store.reused:
            print(f"resumed: {store.reused} finished shard(s) reused from {store.folder}")
    print(table)
    print(f"wrote {out / 'results.json'}, {out / 'table1.md'}, {out / 'runs.csv'} (one row per "
          f"run), {out / 'provenance.json'} (how it was made) and "
          + ", ".join(p.name for p in written[4:]))
    return 0


def _demo(args: argparse.Namespace) -> int:
    """A seeded rollout of the world: a random prey against each predator policy."""
    from sim import PredatorPreyEnv
    from sim.opponents import opponent_names
    from viz.cli import load_opponent_plugins

    load_opponent_plugins(args)
    rng = np.random.default_rng(args.seed)
    print(f"demo: {args.episodes} episodes per opponent, uniformly random prey, seed {args.seed}")
    for name in opponent_names():
        env = PredatorPreyEnv(opponent=name)
        returns = []
        for episode in range(args.episodes):
            env.reset(seed=args.seed + episode)
            total, done = 0.0, False
            while not done:
                _, reward, terminated, truncated, _ = env.step(int(rng.integers(5)))
                total += reward
                done = terminated or truncated
            returns.append(total)
        shown = " ".join(f"{r:.1f}" for r in returns)
        print(f"  {name:>16}: mean {np.mean(returns):8.2f}  episodes: {shown}")
    return 0


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """Help that shows every option's default, except where there is none to show."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False or action.default == [] \
                or "default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """Bad arguments end in one line on stderr (argparse would print the usage too)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def _add_quiet(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quiet", action="store_true",
                        help="no progress bars (they are off anyway when stderr is not a "
                             "terminal)")


def build_parser() -> argparse.ArgumentParser:
    from learning.cluster import INSTALL as RAY_INSTALL
    from sim.opponents import OPPONENT_NAMES
    from viz.cli import add_opponent_plugin_argument, positive_int, sample_size, seed_int

    parser = _Parser(prog="bayeslab", description=DESCRIPTION,
                     formatter_class=_Help)
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of every error, bad input included")
    commands = parser.add_subparsers(dest="command", required=True)
    demo = commands.add_parser(
        "demo", help="seeded demo rollouts of the world", formatter_class=_Help,
        description="Roll the world out: a uniformly random prey against each predator policy "
                    "(the paper's four and those of --opponent-plugin), seeded, and print each "
                    "episode's return.")
    demo.add_argument("--episodes", type=positive_int, default=5,
                      help="episodes per opponent policy")
    demo.add_argument("--seed", type=seed_int, default=0, help="seed of layouts and prey actions")
    add_opponent_plugin_argument(demo)
    demo.set_defaults(run=_demo)

    train = commands.add_parser(
        "train", help="train the policy library (offline stage)", formatter_class=_Help,
        description="Train the library: for each predator policy, a response policy pi and a "
                    "VAE opponent model x that reads only the prey's own observations (A2C "
                    "and the VAE's loss, the paper's section 3). Resumable: an interrupted "
                    "run keeps its checkpoints and the same command goes on from them.")
    train.add_argument("--out", required=True, help="library folder to write")
    train.add_argument("--opponents", nargs="+", metavar="NAME", default=list(OPPONENT_NAMES),
                       help="the predator policies to answer, one pair each, in library order "
                            "(two or more for detection; default: the paper's four, "
                            f"{' '.join(OPPONENT_NAMES)})")
    add_opponent_plugin_argument(train)
    train.add_argument("--reuse", metavar="LIBRARY",
                       help="take the pairs of this library that were trained with exactly this "
                            "run's seed, steps and hyper-parameters as they are (training is "
                            "deterministic: they are the pairs this run would train)")
    train.add_argument("--seed", type=seed_int, default=0, help="run seed")
    from learning.config import TrainConfig

    train.add_argument("--steps", type=positive_int,
                       help=f"world steps per pair (default: {TrainConfig().total_timesteps}, "
                            "as the shipped library was trained)")
    train.add_argument("--workers", type=positive_int, default=os.cpu_count() or 1,
                       help="processes (pairs in parallel; same library as one); with --ray "
                            "and no address, the local Ray instance's CPUs")
    train.add_argument("--ray", nargs="?", const="", metavar="ADDRESS",
                       help="train the pairs as Ray tasks on the cluster at ADDRESS, or on a "
                            "local Ray instance when no ADDRESS is given (the same weights); "
                            "needs the extra: " + RAY_INSTALL)
    train.add_argument("--overwrite", action="store_true",
                       help="replace the library at --out (it is refused otherwise)")
    train.add_argument("--record", metavar="FILE.rrd", help="record a sample of training episodes")
    train.add_argument("--record-every", type=positive_int, default=50, metavar="K",
                       help="with --record: one episode per K batches of each pair")
    _add_quiet(train)
    train.set_defaults(run=_train)

    offline = commands.add_parser(
        "offline", help="Algorithm 1: fit the offline models", formatter_class=_Help,
        description="Algorithm 1: play every response policy against every predator policy "
                    "and fit what the detectors read (the performance, accuracy and "
                    "similarity Gaussians, Deep BPR+'s models, the synced planning world's "
                    "noise and move models); write offline.json and Figures 4-7, and store "
                    "the models in --library when one is given.")
    offline.add_argument("--library", help="policy library folder to fit and store the models "
                                           "in (default: read the shipped one, store nothing)")
    offline.add_argument("--episodes", type=positive_int, default=100,
                         help="episodes per (tau, pi)")
    offline.add_argument("--seed", type=seed_int, default=0, help="seed of the episodes")
    offline.add_argument("--out", required=True, help="folder for offline.json and figures")
    add_opponent_plugin_argument(offline)
    offline.add_argument("--overwrite", action="store_true",
                         help="replace the outputs of an earlier run in --out")
    _add_quiet(offline)
    offline.set_defaults(run=_offline)

    from detection.detectors import DETECTORS
    from detection.models import REWARD_LIKELIHOODS
    from detection.shards import MAX_AUTO_SHARD_RUNS

    evaluate = commands.add_parser(
        "evaluate", help="Algorithm 2: the paper's experiment", formatter_class=_Help,
        description="Algorithm 2: the predators switch policy every `interval` episodes (or "
                    "every K steps); every detector plays its runs, choosing a response "
                    "policy and updating its belief. Writes results.json, table1.md, "
                    "runs.csv (one row per run), provenance.json and the figures into --out. "
                    "Interval 10 plays the paper's switching order, the others a seeded "
                    "draw per run.")
    evaluate.add_argument("--runs", type=positive_int, default=10,
                          help="runs per interval and detector")
    evaluate.add_argument("--intervals", type=_intervals, default=(4, 8, 10, 12),
                          help="comma-separated switching intervals (episodes); interval 10 "
                               "plays the paper's switching order, the others a seeded draw "
                               "per run")
    evaluate.add_argument("--episodes", type=positive_int, default=100, metavar="N",
                          help="episodes per run (the paper's 100)")
    evaluate.add_argument("--segments", type=positive_int, metavar="K",
                          help="runs of K switching segments (K x interval episodes) instead "
                               "of --episodes at every interval: --segments 10 is the reading "
                               "under which the paper's Table 1 rewards grow with the interval")
    evaluate.add_argument("--detectors", nargs="+", metavar="NAME",
                          help=f"detectors to compare (default all: {', '.join(DETECTORS)}, "
                               "and those of the plugins)")
    evaluate.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                          help="a module (dotted name, or a .py file) that registers detectors "
                               "of your own with detection.detectors.register; repeatable")
    add_opponent_plugin_argument(evaluate)
    evaluate.add_argument("--order", help="explicit switching order, comma-separated names of "
                                          "the library's types (and of --novel's)")
    evaluate.add_argument("--novel", metavar="NAME[,NAME]",
                          help="opponents the library has never met, mixed into the schedule "
                               "beside its types; their segments count as unknown, detected "
                               "when a detector flags 'none of these' (a flag in a library "
                               "type's episode or step is a wrong detection); adds the false-alarm "
                               "rate and the novelty detection delay")
    evaluate.add_argument("--switch-steps", type=positive_int, metavar="K",
                          help="the predators switch every K steps, across episode boundaries "
                               "(instead of every interval episodes; --intervals is then unused)")
    evaluate.add_argument("--seed", type=seed_int, default=0, help="seed of schedules and worlds")
    evaluate.add_argument("--reward-likelihood", default="split", choices=REWARD_LIKELIHOODS,
                          help="how the BPR-family beliefs read the episodic reward: split "
                               "(caught or not, then a Gaussian; default) or gaussian (the "
                               "paper's P)")
    evaluate.add_argument("--library", help="policy library folder (default: the shipped one)")
    evaluate.add_argument("--workers", type=positive_int, default=os.cpu_count() or 1,
                          help="processes playing shards side by side (same results as one); "
                               "with --ray, the CPUs the shards are planned for (and, with no "
                               "ADDRESS, the local Ray instance's)")
    evaluate.add_argument("--shard-runs", type=positive_int, metavar="N",
                          help="runs of an interval per shard, the unit of work (same results "
                               "whatever N; default: the fewest shards of at most "
                               f"{MAX_AUTO_SHARD_RUNS} runs that give every worker as many)")
    evaluate.add_argument("--ray", nargs="?", const="", metavar="ADDRESS",
                          help="play the shards as Ray tasks on the cluster at ADDRESS (`ray "
                               "start --head` prints it), or on a local Ray instance when no "
                               "ADDRESS is given; needs the extra: " + RAY_INSTALL)
    evaluate.add_argument("--out", default="runs/evaluate", help="output folder")
    evaluate.add_argument("--overwrite", action="store_true",
                          help="replace the outputs of an earlier run in --out")
    evaluate.add_argument("--fresh", action="store_true",
                          help="ignore the finished shards a killed run left in --out/shards "
                               "(by default they are reused, and only the rest is played)")
    from viz.cli import add_evaluate_record_arguments

    add_evaluate_record_arguments(evaluate)
    _add_quiet(evaluate)
    evaluate.set_defaults(run=_evaluate)

    extend = commands.add_parser(
        "extend", help="a new response for an opponent the library never met",
        formatter_class=_Help,
        description="Train a pair (pi, x) against an opponent the library holds none for, "
                    "warm-started from the library pair that does best against it (its "
                    "weights as the start, or with --warm-start kickstart a fresh policy "
                    "taught by it), fit the bigger library's offline models and write "
                    "it to --out; --cold also trains a cold start beside it and reports both "
                    "(steps to a mean reward of 9, learning curves) in --report.")
    extend.add_argument("--library", help="the policy library to extend (default: the shipped "
                                          "one)")
    extend.add_argument("--opponent", required=True, help="the new opponent's name")
    add_opponent_plugin_argument(extend)
    extend.add_argument("--out", required=True, help="library folder to write")
    extend.add_argument("--steps", type=positive_int,
                        help="world steps of training (default: the library pairs' own)")
    extend.add_argument("--warm-episodes", type=sample_size, metavar="N",
                        help="episodes each library pair plays against the opponent to choose "
                             "the warm start (default: detection.extend.ExtendConfig's)")
    extend.add_argument("--episodes", type=positive_int, default=100,
                        help="offline episodes per (tau, pi) of the bigger library")
    extend.add_argument("--seed", type=seed_int, default=0,
                        help="seed of the warm-start and offline episodes")
    extend.add_argument("--cold", action="store_true",
                        help="also train a cold start, for the comparison")
    extend.add_argument("--warm-start", choices=WARM_START_CHOICES, default="copy",
                        metavar="NAME",
                        help="how the new pair begins from the best old one: 'copy' (its "
                             "weights) or 'kickstart' (a fresh policy taught by it, Schmitt et "
                             "al. 2018; see learning.train.WarmStart)")
    extend.add_argument("--kickstart-lambda", type=_nonnegative_float, metavar="L",
                        help="kickstart: the distillation weight at the start (default: "
                             "learning.train.WarmStart's)")
    extend.add_argument("--kickstart-steps", type=positive_int, metavar="N",
                        help="kickstart: world steps over which the distillation weight "
                             "decays linearly to 0 (default: learning.train.WarmStart's)")
    extend.add_argument("--train-seed", type=seed_int, metavar="SEED",
                        help="run seed of the new pair's training (and the cold start's; "
                             "default the library pairs' own)")
    extend.add_argument("--workers", type=positive_int, default=os.cpu_count() or 1,
                        help="processes (the warm and cold starts side by side)")
    extend.add_argument("--report", default="runs/extend",
                        help="folder for extend.json and learning_curves.png")
    extend.add_argument("--overwrite", action="store_true",
                        help="replace the library at --out and the outputs of an earlier "
                             "extend in --report (they are refused otherwise)")
    _add_quiet(extend)
    extend.set_defaults(run=_extend)

    from viz.cli import add_record_parser

    add_record_parser(commands)
    return parser


_ROOT = Path(__file__).resolve().parent
_OWN_CODE = (*(f"{_ROOT / d}{os.sep}" for d in ("sim", "learning", "detection", "viz")),
             str(Path(__file__).resolve()))
"""Where bayes-lab's own checks of its input live: a ValueError raised there is bad input."""


def _raised_where(error: BaseException) -> str:
    """The file of the innermost frame of `error`'s traceback."""
    tb = error.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return "" if tb is None else tb.tb_frame.f_code.co_filename


def _plugin_in(error: BaseException) -> str | None:
    """The plugin (detector or opponent) one of whose frames is in `error`'s traceback, or in
    that of the worker process it came from (a pool re-raises it with the worker's traceback as
    text)."""
    from sim.plugins import plugin_files

    files = plugin_files()
    tb = error.__traceback__
    while tb is not None:
        plugin = files.get(tb.tb_frame.f_code.co_filename)
        if plugin is not None:
            return plugin
        tb = tb.tb_next
    remote = getattr(error.__cause__, "tb", "")  # concurrent.futures' _RemoteTraceback
    return next((p for f, p in files.items() if f'"{f}"' in remote), None)


def _interrupted(signum: int, frame: object) -> NoReturn:
    raise KeyboardInterrupt  # SIGTERM ends as Ctrl-C does: workers stopped, nothing half-written


def main(argv: list[str] | None = None) -> int:
    import signal
    import traceback

    previous = signal.signal(signal.SIGTERM, _interrupted)
    args = argparse.Namespace()
    locks = ExitStack()  # the folders the command writes (`learning.files.folder_lock`)
    try:
        args = build_parser().parse_args(argv)
        args.argv = sys.argv[1:] if argv is None else list(argv)  # for provenance.json
        args.locks = locks
        return args.run(args)
    except KeyboardInterrupt:
        print(f"bayeslab: interrupted; {getattr(args, 'kept', _NOTHING_KEPT)}", file=sys.stderr)
        return 130
    except (ValueError, OSError) as error:
        plugin = _plugin_in(error)
        own = _raised_where(error).startswith(_OWN_CODE)
        if getattr(args, "debug", False) or plugin is not None \
                or not (own or isinstance(error, OSError)):
            traceback.print_exception(error)
            where = (f"in plugin {plugin!r}" if plugin is not None
                     else "outside bayes-lab's checks of its input (a bug?)")
            print(f"bayeslab: error {where}: {error}", file=sys.stderr)
            return 1
        # bad input or an unwritable path: one line
        print(f"bayeslab: error: {error}", file=sys.stderr)
        return 2
    finally:
        locks.close()
        signal.signal(signal.SIGTERM, previous)


_NOTHING_KEPT = ("no output was left half-written (a command writes its outputs at once, "
                 "when it ends)")


if __name__ == "__main__":
    sys.exit(main())
