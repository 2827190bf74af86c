"""The in-context opponent-modelling protocol: seen and unseen teams at ratios."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import bayeslab
from detection.experiment import ExperimentConfig, _true_types
from detection.protocol import ProtocolConfig, ratio_teams, run_protocol, seed_spread
from learning.library import DEFAULT_LIBRARY, load_library

PAPER = ("vertical", "horizontal", "clockwise", "counterclockwise")
UNSEEN = ("pool-vertical-noisy", "pool-surround-1m", "pool-orbit-20")
POOL_ARGS = ["--pool", *PAPER, *UNSEEN, "--opponent-plugin", "sim.pool", "--split", "41"]
"""A pool of seven whose seeded split (seed 41) leaves the shipped library's four seen."""


def test_the_tiny_pool_splits_into_the_shipped_librarys_types_and_three_unseen(forget_plugins):
    from sim.pool import split

    assert split([*PAPER, *UNSEEN], 41) == (list(PAPER), list(UNSEEN))


def test_a_tiny_protocol_plays_end_to_end(tmp_path, forget_plugins):
    out = tmp_path / "protocol"
    assert bayeslab.main(["protocol", *POOL_ARGS, "--ratios", "4:0,2:2,0:3",
                          "--switch-every", "2,random", "--seeds", "2", "--runs", "1",
                          "--episodes", "4", "--detectors", "bayes-lab-sync-step", "oracle",
                          "--workers", "1", "--out", str(out), "--quiet"]) == 0
    report = json.loads((out / "protocol.json").read_text())
    assert [(r["ratio"], r["E"], len(r["seen"]), len(r["unseen"])) for r in report["rows"]] == [
        ([4, 0], 2, 4, 0), ([4, 0], "random", 4, 0), ([2, 2], 2, 2, 2), ([2, 2], "random", 2, 2),
        ([0, 3], 2, 0, 3), ([0, 3], "random", 0, 3)]
    for row in report["rows"]:
        assert set(row["seen"]) <= set(PAPER) and set(row["unseen"]) <= set(UNSEEN)
        assert list(row["detectors"]) == ["bayes-lab-sync-step", "oracle", "best-single"]
        assert row["best_single"] in PAPER
        best = row["detectors"].pop("best-single")  # it never flags
        assert best["false_alarms"] in (None, 0.0) and best["flag_delay"] is None
        for measures in row["detectors"].values():
            assert math.isfinite(measures["return"]["mean"]) and measures["return"]["std"] >= 0
            if not row["unseen"]:
                assert 0 <= measures["seen_detection"]["mean"] <= 1
            elif row["seen"]:  # None where every test seed's runs drew unseen teams alone
                value = measures["seen_detection"]["mean"]
                assert value is None or 0 <= value <= 1
            else:
                assert measures["seen_detection"]["mean"] is None
            assert (measures["flag_delay"] is None) == (not row["unseen"])
    assert (out / "protocol-2-2.png").stat().st_size > 0
    assert "## ratio 0:3, E = 2" in (out / "protocol.md").read_text()


def test_every_run_draws_its_schedule_from_the_teams_alone():
    names = [*PAPER, *UNSEEN]
    config = ExperimentConfig(runs=6, episodes=12, intervals=(2,), novel=UNSEEN,
                              teams=("clockwise", "pool-orbit-20", "pool-surround-1m"))
    types = _true_types(config, 2, names, 5, range(6))
    assert set(np.unique(types).tolist()) == {2, 5, 6}
    by_episode = types[:, :, 0]
    assert (by_episode[:, ::2] == by_episode[:, 1::2]).all()  # a switch every 2 episodes
    assert len({tuple(row) for row in by_episode}) > 1  # each run draws its own
    with pytest.raises(ValueError, match="not given with an order"):
        ExperimentConfig(teams=("vertical", "horizontal"), order=("vertical",))


def test_a_ratios_teams_are_a_seeded_draw_of_each_half():
    config = ProtocolConfig(PAPER, UNSEEN, ratios=((2, 2),))
    seen, unseen = ratio_teams(config, (2, 2))
    assert len(seen) == 2 and set(seen) <= set(PAPER)
    assert len(unseen) == 2 and set(unseen) <= set(UNSEEN)
    assert ratio_teams(config, (2, 2)) == (seen, unseen)


def test_seed_spread_is_over_the_groups_means():
    assert seed_spread([1.0, 3.0, 5.0, 7.0], 2) == {"mean": 4.0, "std": 2.0}
    assert seed_spread([None, None], 2) == {"mean": None, "std": None}


@pytest.mark.parametrize(("bad", "says"), [
    (["--pool", *PAPER, "nobody", "--opponent-plugin", "sim.pool"], "nobody"),
    ([*POOL_ARGS, "--ratios", "5:0"], "ratio 5:0 asks for teams the halves do not hold"),
    ([*POOL_ARGS, "--ratios", "4:4"], "ratio 4:4"),
    ([*POOL_ARGS, "--ratios", "4-0"], "a ratio is seen:unseen"),
    (["--pool", *PAPER, *UNSEEN, "vertical", "--opponent-plugin", "sim.pool", "--ratios", "2:2"],
     "'vertical' is named twice"),
    ([*POOL_ARGS, "--switch-every", "0"], "--switch-every"),
    (["--pool", *PAPER, *UNSEEN, "--opponent-plugin", "sim.pool", "--split", "0",
      "--ratios", "2:2"], "are not the seen half"),
])
def test_bad_protocol_input_is_one_line_and_exit_2(bad, says, tmp_path, capsys, forget_plugins):
    try:
        code = bayeslab.main(["protocol", *bad, "--out", str(tmp_path / "p"), "--quiet"])
    except SystemExit as exit:  # argparse's refusals
        code = exit.code
    assert code == 2
    err = capsys.readouterr().err
    assert says in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "p").exists()


def test_the_library_must_hold_the_seen_half():
    from detection.protocol import run_protocol

    with pytest.raises(ValueError, match="bayeslab train --opponents"):
        run_protocol(load_library(DEFAULT_LIBRARY), ProtocolConfig(PAPER[:3], UNSEEN,
                                                                 ratios=((3, 0),)))


def test_a_fixed_detector_plays_its_response_throughout():
    from detection.detectors import DETECTORS, make_detector
    from detection.offline import OfflineContext
    from detection.protocol import protocol_detectors
    from detection.signals import EpisodeSignals

    models = OfflineContext.of(load_library(DEFAULT_LIBRARY)).models
    with protocol_detectors():
        detector = make_detector("fixed-2", models)
    assert "fixed-2" not in DETECTORS  # registered for the block's time only
    for reward in (0.0, 10.0):
        assert detector.choose() == 2
        detector.update(EpisodeSignals(policy=2, reward=reward, caught=reward == 0))
    assert detector.belief().tolist() == [0.25] * 4 and not detector.novel()


def test_drawn_segment_lengths_stay_in_their_range_and_never_repeat_a_team():
    from detection.schedule import drawn_schedule

    rng = np.random.default_rng(7)
    types = drawn_schedule(400, (2, 20), 4, rng)
    edges = np.flatnonzero(np.diff(types)) + 1
    lengths = np.diff(np.concatenate([[0], edges]))  # every segment but the last, cut short
    assert lengths.min() >= 2 and lengths.max() <= 20 and len(set(lengths.tolist())) > 5
    again = drawn_schedule(400, (2, 20), 4, np.random.default_rng(7))
    assert again.tolist() == types.tolist()


def test_e_random_plays_one_block_of_drawn_segments(forget_plugins):
    from detection.protocol import RANDOM, RANDOM_LENGTHS, experiment_config, protocol_detectors

    config = ProtocolConfig(PAPER, UNSEEN, ratios=((2, 1),), switch_every=(RANDOM,), runs=3,
                            episodes=60, seeds=1, detectors=("oracle",))
    with protocol_detectors():
        experiment = experiment_config(config, (2, 1), RANDOM)
    assert experiment.segment_lengths == RANDOM_LENGTHS
    names = [*PAPER, *UNSEEN]
    types = _true_types(experiment, RANDOM_LENGTHS[1], names, 5, range(3))[:, :, 0]
    for run in types:
        switches = np.flatnonzero(np.diff(run)) + 1
        assert np.diff(switches).min() >= RANDOM_LENGTHS[0]
        assert np.diff(switches).max() <= RANDOM_LENGTHS[1]
    with pytest.raises(ValueError, match="segment_lengths"):
        ExperimentConfig(segment_lengths=(0, 3))
    with pytest.raises(ValueError, match="at least 1 or 'random'"):
        ProtocolConfig(PAPER, UNSEEN, ratios=((2, 1),), switch_every=("often",))


def test_the_pool_oracle_earns_the_oracles_return_on_seen_teams_and_its_own_on_unseen(
        tmp_path, forget_plugins):
    from detection.offline import OfflineConfig, fit_offline
    from detection.protocol import run_protocol
    from learning.library import Library
    from sim.plugins import load_plugins

    load_plugins(["sim.pool"])
    import sim.pool

    sim.pool.register_families()
    assert bayeslab.main(["train", "--opponent-plugin", "sim.pool", "--opponents", *UNSEEN,
                          "--steps", "1", "--workers", "1", "--out", str(tmp_path / "cold"),
                          "--quiet"]) == 0
    shipped = load_library(DEFAULT_LIBRARY)
    pool = Library({**shipped.pairs, **load_library(tmp_path / "cold").pairs}, shipped.world)
    fit_offline(pool, OfflineConfig(episodes=1), progress=False)
    config = ProtocolConfig(PAPER, UNSEEN, ratios=((4, 0), (0, 3)), switch_every=(2,),
                            seeds=1, runs=2, episodes=4, detectors=("oracle",),
                            opponent_plugins=("sim.pool",))
    rows = run_protocol(shipped, config, progress=False, pool_library=pool)["rows"]
    seen_only, unseen_only = (row["detectors"] for row in rows)
    assert seen_only["pool-oracle"]["return"] == seen_only["oracle"]["return"]
    assert unseen_only["pool-oracle"]["return"] != unseen_only["oracle"]["return"]
    with pytest.raises(ValueError, match="no pair for 'pool-vertical-noisy'"):
        run_protocol(shipped, config, progress=False,
                     pool_library=Library({**shipped.pairs}, shipped.world))


def test_by_default_the_protocol_plays_every_detector_and_the_bandit_forms_once(forget_plugins):
    from detection.detectors import DETECTORS
    from detection.protocol import experiment_config, protocol_detectors

    before = list(DETECTORS)
    from detection.map_choice import MAP_DETECTORS
    config = ProtocolConfig(PAPER, UNSEEN, ratios=((2, 1),), runs=1, episodes=2, seeds=1)
    with protocol_detectors():
        from detection.novel_response import BANDIT_DETECTORS

        names = experiment_config(config, (2, 1), 20).detectors
    fixed = tuple(f"fixed-{k}" for k in range(len(PAPER)))
    assert names == (*before, *MAP_DETECTORS, *BANDIT_DETECTORS, *fixed)


def test_two_processes_give_the_rows_of_one(forget_plugins):
    from sim.plugins import load_plugins

    load_plugins(["sim.pool"])
    config = ProtocolConfig(PAPER, UNSEEN, ratios=((2, 2), (0, 3)), switch_every=(2,),
                            seeds=2, runs=1, episodes=3,
                            detectors=("bayes-lab-sync-step", "bpr-plus", "oracle"),
                            opponent_plugins=("sim.pool",))
    library = load_library(DEFAULT_LIBRARY)
    one = run_protocol(library, config, progress=False)
    assert run_protocol(library, config, workers=2, progress=False) == one


def test_search_adds_a_row_per_detector_on_the_same_runs(tmp_path, forget_plugins):
    out = tmp_path / "protocol"
    assert bayeslab.main(["protocol", *POOL_ARGS, "--ratios", "0:3", "--switch-every", "2",
                          "--seeds", "2", "--runs", "1", "--episodes", "3", "--detectors",
                          "bayes-lab-sync-step", "oracle", "--search", "1,2", "--workers", "1",
                          "--out", str(out), "--quiet"]) == 0
    report = json.loads((out / "protocol.json").read_text())
    assert report["search"]["rollouts"] == 1 and report["search"]["depth"] == 2
    (row,) = report["rows"]
    assert list(row["detectors"]) == ["bayes-lab-sync-step", "oracle", "best-single",
                                      "bayes-lab-sync-step+search", "oracle+search"]
    for name in ("bayes-lab-sync-step", "oracle"):
        assert math.isfinite(row["detectors"][name + "+search"]["return"]["mean"])
    # the oracle's flag reads the truth, whatever moves it plays
    assert row["detectors"]["oracle+search"]["flag_delay"] == row["detectors"]["oracle"][
        "flag_delay"]
    assert "oracle+search" in (out / "protocol.md").read_text()
