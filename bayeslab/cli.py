"""The `bayeslab` command line: the parser of every sub-command, and `main`, which runs one
and turns bad input into one line on stderr."""

from __future__ import annotations

import argparse
import os
import sys
from contextlib import ExitStack
from pathlib import Path
from typing import NoReturn

from bayeslab import commands
from bayeslab.arguments import (
    WARM_START_CHOICES,
    add_evaluate_record_arguments,
    add_opponent_plugin_argument,
    add_search_argument,
    intervals,
    nonnegative_float,
    positive_int,
    ratios,
    sample_size,
    seed_int,
    switch_every,
)

DESCRIPTION = """\
Bayes-Lab: a prey that tells which policy the predators play from its own senses, and
plays the response policy to it. `demo` rolls the world out; `train` trains the library of
response policies and opponent models; `offline` fits the detectors' models to a library
(Algorithm 1); `evaluate` runs the paper's experiment (Algorithm 2: every detector, switching
predators) on the shipped library or yours; `extend` adds a pair for an opponent the library
never met; `record` and `replay` write and show rerun
recordings; `diversity` and `protocol` measure a pool of predator teams and play the detectors
against its seen and unseen halves. `bayeslab COMMAND --help` says what each takes."""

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


def _add_protocol(subcommands: argparse._SubParsersAction) -> None:
    from detection.protocol import RATIOS, SWITCH_EVERY

    protocol = subcommands.add_parser(
        "protocol", help="seen and unseen predator teams at OMIS's ratios",
        formatter_class=_Help,
        description="The in-context opponent-modelling protocol (OMIS): the pool is split "
                    "into a seen half (the library's types) and an unseen half by a seeded "
                    "draw; at each seen:unseen ratio the predators switch every E episodes "
                    "among that many teams of each half. Every detector's average return per "
                    "episode, detection on the seen teams' episodes and novelty flags on the "
                    "unseen ones, mean and standard deviation over the test seeds. Writes "
                    "protocol.json, protocol.md and a figure per ratio.")
    protocol.add_argument("--pool", nargs="+", metavar="NAME", default=None,
                          help="the teams (default: sim.pool.POOL, with --opponent-plugin "
                               "sim.pool and the examples chaser.py and ambush.py)")
    protocol.add_argument("--split", type=seed_int, default=0, metavar="SEED",
                          help="seed of the pool's seen/unseen split (sim.pool.split)")
    protocol.add_argument("--library", help="the library trained on the seen half (default: "
                                            "the shipped one)")
    protocol.add_argument("--pool-oracle", metavar="LIBRARY", default=None,
                          help="a library with a pair for every team of the pool (the seen "
                               "half's the library's own, one trained cold against each unseen "
                               "team): adds the pool-oracle row, oracle played with it")
    protocol.add_argument("--in-context", nargs="+", metavar="MODEL", default=(),
                          help="in-context models (`bayeslab in-context`) trained on the "
                               "library: adds the in-context row, or in-context-actions for "
                               "a model that reads the predators' actions (a reference)")
    protocol.add_argument("--ratios", type=ratios, default=RATIOS, metavar="S:U,...",
                          help="seen:unseen ratios (default: " +
                               ",".join(f"{s}:{u}" for s, u in RATIOS) + ")")
    protocol.add_argument("--switch-every", type=switch_every, default=SWITCH_EVERY,
                          metavar="E,...", help="episodes between the switches, or 'random' "
                                                "(segments of 2 to 20 episodes; default: "
                                                + ",".join(map(str, SWITCH_EVERY)) + ")")
    protocol.add_argument("--seeds", type=positive_int, default=5, help="test seeds")
    protocol.add_argument("--runs", type=positive_int, default=4, help="runs per test seed")
    protocol.add_argument("--episodes", type=positive_int, default=100, help="episodes a run")
    protocol.add_argument("--seed", type=seed_int, default=0,
                          help="seed of the ratios' teams, the schedules and the layouts")
    protocol.add_argument("--detectors", nargs="+", metavar="NAME", default=None,
                          help="detectors to compare (default: all, and the bandit forms of "
                               "the flagging ones, detection.novel_response)")
    protocol.add_argument("--workers", type=positive_int, default=os.cpu_count() or 1,
                          help="processes playing shards side by side (same results as one)")
    add_search_argument(protocol)
    _add_outputs(protocol, "runs/protocol")
    _add_quiet(protocol)
    protocol.set_defaults(run=commands.protocol)


def _add_in_context(subcommands: argparse._SubParsersAction) -> None:
    from learning.in_context import READS, InContextConfig

    defaults = InContextConfig()
    parser = subcommands.add_parser(
        "in-context", help="train the in-context baseline (TAO) on a library's episodes",
        formatter_class=_Help,
        description="The in-context baseline (TAO, Jing et al. 2024): a context encoder over "
                    "the last C episodes and a decision transformer conditioned on it, "
                    "trained offline on episodes of the library's responses against their "
                    "own teams. Writes one model file for `bayeslab protocol --in-context`.")
    parser.add_argument("--library", help="the library whose pairs play the dataset "
                                          "(default: the shipped one)")
    parser.add_argument("--out", required=True, metavar="MODEL",
                        help="the model file to write")
    parser.add_argument("--reads", choices=READS, default=defaults.reads,
                        help="what a context step holds: the prey's senses, or those and the "
                             "predators' true actions (a reference)")
    parser.add_argument("--episodes", type=positive_int, default=300,
                        help="dataset episodes per library pair")
    parser.add_argument("--embedding-iterations", type=positive_int,
                        default=defaults.embedding_iterations, help="stage 1's batches")
    parser.add_argument("--response-iterations", type=positive_int,
                        default=defaults.response_iterations, help="stage 2's batches")
    parser.add_argument("--seed", type=seed_int, default=0,
                        help="seed of the dataset's layouts and of the training")
    add_opponent_plugin_argument(parser)
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the model at --out (it is refused otherwise)")
    _add_quiet(parser)
    parser.set_defaults(run=commands.in_context)


def _add_outputs(parser: argparse.ArgumentParser, default: str) -> None:
    """`--out` (default `default`), `--opponent-plugin` and `--overwrite` of a command that
    plays opponents and writes a folder of outputs."""
    parser.add_argument("--out", default=default, help="folder for the outputs")
    add_opponent_plugin_argument(parser)
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the outputs of an earlier run in --out")


def _add_quiet(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quiet", action="store_true",
                        help="no progress bars (they are off anyway when stderr is not a "
                             "terminal)")


def build_parser() -> argparse.ArgumentParser:
    from learning.infra.cluster import INSTALL as RAY_INSTALL
    from sim.opponents import OPPONENT_NAMES

    parser = _Parser(prog="bayeslab", description=DESCRIPTION,
                     formatter_class=_Help)
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of every error, bad input included")
    subcommands = parser.add_subparsers(dest="command", required=True)
    demo = subcommands.add_parser(
        "demo", help="seeded demo rollouts of the world", formatter_class=_Help,
        description="Roll the world out: a uniformly random prey against each predator policy "
                    "(the paper's four and those of --opponent-plugin), seeded, and print each "
                    "episode's return.")
    demo.add_argument("--episodes", type=positive_int, default=5,
                      help="episodes per opponent policy")
    demo.add_argument("--seed", type=seed_int, default=0, help="seed of layouts and prey actions")
    add_opponent_plugin_argument(demo)
    demo.set_defaults(run=commands.demo)

    diversity = subcommands.add_parser(
        "diversity", help="how different the predator teams are (OMIS's measure)",
        formatter_class=_Help,
        description="The KL divergence of every two predator teams' move distributions, mean "
                    "per predator over the states of a shared set of episodes (every team's "
                    "episodes against a uniformly random prey); the share of pairs above 1 "
                    "nat, as OMIS reports it. Writes diversity.json and diversity.png.")
    diversity.add_argument("--opponents", nargs="+", metavar="NAME", default=None,
                           help="the teams, each stating its move probabilities (default: "
                                "every registered one)")
    diversity.add_argument("--episodes", type=positive_int, default=20,
                           help="episodes against each team whose states are pooled")
    diversity.add_argument("--seed", type=seed_int, default=0,
                           help="seed of the layouts and the prey's moves")
    _add_outputs(diversity, "runs/diversity")
    diversity.set_defaults(run=commands.diversity)

    _add_protocol(subcommands)
    _add_in_context(subcommands)

    train = subcommands.add_parser(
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
    train.add_argument("--reuse", metavar="LIBRARY", nargs="+",
                       help="take the pairs of these libraries that were trained with exactly "
                            "this run's seed, steps and hyper-parameters as they are (training "
                            "is deterministic: they are the pairs this run would train); the "
                            "first library's where two hold one")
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
    train.set_defaults(run=commands.train)

    offline = subcommands.add_parser(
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
    offline.set_defaults(run=commands.offline)

    from detection.detectors import DETECTORS
    from detection.shards import MAX_AUTO_SHARD_RUNS, SPLIT_DETECTORS_BELOW
    from detection.signal_models import REWARD_LIKELIHOODS

    evaluate = subcommands.add_parser(
        "evaluate", help="Algorithm 2: the paper's experiment", formatter_class=_Help,
        description="Algorithm 2: the predators switch policy every `interval` episodes (or "
                    "every K steps); every detector plays its runs, choosing a response "
                    "policy and updating its belief. Writes results.json, table1.md, "
                    "runs.csv (one row per run), provenance.json and the figures into --out. "
                    "Interval 10 plays the paper's switching order, the others a seeded "
                    "draw per run.")
    evaluate.add_argument("--runs", type=positive_int, default=10,
                          help="runs per interval and detector")
    evaluate.add_argument("--intervals", type=intervals, default=(4, 8, 10, 12),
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
    add_search_argument(evaluate)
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
                               f"{MAX_AUTO_SHARD_RUNS} runs that give every worker as many, "
                               "or, where those would hold fewer than "
                               f"{SPLIT_DETECTORS_BELOW} runs, the detectors cut in two "
                               "first)")
    evaluate.add_argument("--ray", nargs="?", const="", metavar="ADDRESS",
                          help="play the shards as Ray tasks on the cluster at ADDRESS (`ray "
                               "start --head` prints it), or on a local Ray instance when no "
                               "ADDRESS is given; needs the extra: " + RAY_INSTALL)
    evaluate.add_argument("--out", default="runs/evaluate", help="output folder")
    evaluate.add_argument("--overwrite", action="store_true",
                          help="replace the outputs of an earlier run in --out")
    evaluate.add_argument("--fresh", action="store_true",
                          help="discard the finished shards a killed run left in --out/shards "
                               "and play every shard (by default this run's are reused, and "
                               "another config's, library's or code's are refused)")
    add_evaluate_record_arguments(evaluate)
    _add_quiet(evaluate)
    evaluate.set_defaults(run=commands.evaluate)

    extend = subcommands.add_parser(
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
                             "the warm start (default: learning.extend.ExtendConfig's)")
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
    extend.add_argument("--kickstart-lambda", type=nonnegative_float, metavar="L",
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
    extend.set_defaults(run=commands.extend)

    add_record_parser(subcommands)
    return parser


def add_record_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add the `record` and `replay` sub-commands to an argparse sub-parser collection.

    Args:
        subparsers: what `ArgumentParser.add_subparsers()` returned.
    """
    from sim.opponents import OPPONENT_NAMES
    from viz.policy_recording import RANDOM_POLICY

    rec = subparsers.add_parser(
        "record", help="record seeded rollouts into a rerun .rrd file (headless)",
        description="Record seeded rollouts of the world into a rerun .rrd file, without a "
                    "viewer. The prey plays a response policy of a trained library (greedily) "
                    "or, with --policy random, uniformly random actions seeded by --seed.")
    rec.add_argument("--opponent", default=OPPONENT_NAMES[0],
                     help="the predators' policy: one of the paper's four "
                          f"({', '.join(OPPONENT_NAMES)}) or of --opponent-plugin "
                          "(default: %(default)s)")
    add_opponent_plugin_argument(rec)
    rec.add_argument("--policy", default=RANDOM_POLICY,
                     help="the prey's policy: a library response policy, named after the "
                          "predator policy it answers, or random (default: %(default)s)")
    rec.add_argument("--library", metavar="PATH", default=None,
                     help="policy library folder (default: the shipped one, "
                          "learning/default_library)")
    rec.add_argument("--episodes", type=positive_int, default=5,
                     help="number of episodes (default: %(default)s)")
    rec.add_argument("--seed", type=seed_int, default=0,
                     help="seed of the layouts (episode k: seed + k), the predators' noise and "
                          "the random prey's actions (default: %(default)s)")
    rec.add_argument("--out", metavar="FILE.rrd", default=None,
                     help="the file to write (default: runs/record_OPPONENT[_POLICY]_seedSEED"
                          ".rrd)")
    rec.add_argument("--prefix", default="rollout",
                     help="entity-path prefix of the episodes in the file (default: %(default)s)")
    rec.set_defaults(run=commands.record)

    rep = subparsers.add_parser(
        "replay", help="open a .rrd recording in the rerun viewer",
        description="Check a .rrd recording and open it in the rerun viewer; without a display, "
                    "print how to open it and what it holds.")
    rep.add_argument("file", metavar="FILE.rrd", help="the recording")
    rep.set_defaults(run=commands.replay)



_ROOT = Path(__file__).resolve().parents[1]
_OWN_CODE = tuple(f"{_ROOT / d}{os.sep}" for d in ("bayeslab", "sim", "learning", "detection",
                                                  "viz"))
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
    locks = ExitStack()  # the folders the command writes (`learning.infra.files.folder_lock`)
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
        if getattr(args, "debug", False) or not (own or isinstance(error, OSError)):
            traceback.print_exception(error)
            where = (f"in plugin {plugin!r}" if plugin is not None
                     else "outside bayes-lab's checks of its input (a bug?)")
            print(f"bayeslab: error {where}: {error}", file=sys.stderr)
            return 1
        # bad input (a plugin's too, refused by bayes-lab's own checks) or an unwritable
        # path: one line
        where = "" if plugin is None else f" in plugin {plugin!r}"
        print(f"bayeslab: error{where}: {error}", file=sys.stderr)
        return 2
    finally:
        locks.close()
        signal.signal(signal.SIGTERM, previous)


_NOTHING_KEPT = ("no output was left half-written (a command writes its outputs at once, "
                 "when it ends)")


if __name__ == "__main__":
    sys.exit(main())
