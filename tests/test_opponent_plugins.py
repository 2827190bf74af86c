"""Predator policies of your own: registered, played by every layer, refused in one line when bad;
libraries of any size, their types named everywhere."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

import bayeslab
import sim
from detection.experiment import ExperimentConfig, run_experiment
from detection.ideal import move_probabilities
from detection.offline import OfflineConfig, fit_offline
from learning.library import Library, load_library
from learning.train import reusable, train_library
from sim.actions import LEFT, STANDBY, UP
from sim.opponents import (
    OPPONENT_NAMES,
    OPPONENTS,
    Opponent,
    PredatorView,
    opponent_names,
    predator_actions,
    register_opponent,
    seed_key,
)
from sim.plugins import load_plugins
from sim.scenario import predator_positions
from sim.worlds import check_opponents

AMBUSH = str(Path(__file__).resolve().parents[1] / "examples" / "ambush.py")
CONFIG = sim.DEFAULT_CONFIG

pytestmark = pytest.mark.usefixtures("forget_plugins")


def test_the_papers_four_come_first_and_keep_their_seed_keys():
    assert opponent_names()[:4] == OPPONENT_NAMES
    assert [seed_key(n) for n in OPPONENT_NAMES] == [0, 1, 2, 3]
    # Another name's key is the name's own, whichever plugins a process loaded.
    assert seed_key("ambush") == seed_key("ambush") > 3 and seed_key("ambush") != seed_key("x")


def test_ambush_waits_at_its_post_and_charges_a_prey_near_it_by_hand():
    load_plugins([AMBUSH])
    ambush = OPPONENTS["ambush"]
    # Obstacles at (2, 0) and (-2, 0); posts 0.5 + 0.3 + 0.1 = 0.9 m off each, towards the
    # centre turned by k * 120 degrees: predator 0 at (1.1, 0), predator 1 at
    # (-2 + 0.9 cos 120, 0.9 sin 120) = (-2.45, 0.779), predator 2 at (2.45, 0.779).
    obstacles = np.array([[[2.0, 0.0], [-2.0, 0.0]]])
    post1 = [-2.0 + 0.9 * np.cos(2 * np.pi / 3), 0.9 * np.sin(2 * np.pi / 3)]
    prey = [2.45, 0.779 + 1.0]  # 1 m above predator 2's post: within the 1.5 m charge radius
    positions = np.array([[prey, [1.6, 0.0], post1, [2.45, 0.779]]])
    view = PredatorView(positions, obstacles)
    # 0 walks left to its post; 1 stands at its post; 2 charges the prey straight above.
    assert ambush.choose(view, CONFIG).tolist() == [[LEFT, STANDBY, UP]]
    quiet = np.full((1, 3, 2), 0.999)
    assert predator_actions(opponent_names().index("ambush"), view, quiet, CONFIG).tolist() == [
        [LEFT, STANDBY, UP]]
    # Its move probabilities (the ideal observer's): 0.95 + 0.01 on the chosen move.
    p = ambush.move_probabilities(view, CONFIG)
    assert np.allclose(p.sum(-1), 1.0) and np.allclose(p[0, 2, UP], 0.96)


def test_the_ideal_observer_reads_a_plugins_move_probabilities_off_the_prey_observations():
    load_plugins([AMBUSH])
    env = sim.PredatorPreyEnv(opponent="ambush")
    obs, _ = env.reset(seed=4)
    p = move_probabilities(obs[None], ["vertical", "ambush"], CONFIG)
    assert p.shape == (2, 1, 3, 5) and np.allclose(p.sum(-1), 1.0)
    quiet = np.full((1, 3, 2), 0.999)
    positions = env.world.positions()[None, :4]
    view = PredatorView(positions, env.world.positions()[None, 4:6])
    seen = predator_positions(obs)[:, 0] != CONFIG.mask_value
    assert seen.any()
    chosen = OPPONENTS["ambush"].act(view, quiet, CONFIG)[0]
    assert (p[1, 0][seen].argmax(-1) == chosen[seen]).all()


def test_a_plugin_opponent_plays_in_the_env_the_vector_and_forks_alike():
    load_plugins([AMBUSH])
    env = sim.PredatorPreyEnv(opponent="ambush")
    env.reset(seed=3)
    vec = sim.vector.VectorPredatorPrey(2, opponent=["ambush", "vertical"])
    vec.reset(seed=[3, 9])
    fork = env.snapshot().fork()
    assert fork.opponent == "ambush" and vec.opponents == ["ambush", "vertical"]
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = int(rng.integers(5))
        obs, _, _, _, info = env.step(a)
        fobs, _, _, _, fork_info = fork.step(a)
        vobs, _, _, _, vinfo = vec.step(np.array([a, 4]))
        assert obs.tobytes() == fobs.tobytes() == vobs[0].tobytes()
        assert info["predator_actions"].tolist() == vinfo["predator_actions"][0].tolist() == \
            fork_info["predator_actions"].tolist()


def _write_plugin(folder: Path, name: str, body: str) -> str:
    path = folder / f"{name}.py"
    path.write_text("import numpy as np\nfrom sim.opponents import Opponent, register_opponent\n\n"
                    f"@register_opponent\nclass Bad(Opponent):\n    name = {name!r}\n\n"
                    f"    def act(self, view, noise, config):\n        {body}\n")
    return str(path)


@pytest.mark.parametrize(("body", "what"), [
    ("return np.zeros((len(noise), 2), dtype=int)", "shape (2, 2)"),
    ("return np.full(noise.shape[:2], 7)", "values 7..7"),
    ("return np.zeros(noise.shape[:2])", "dtype float64"),
])
def test_a_plugin_returning_bad_actions_is_refused_in_one_line_before_anything_is_written(
        tmp_path, capsys, body, what):
    plugin = _write_plugin(tmp_path, "bad", body)
    load_plugins([plugin])
    with pytest.raises(ValueError, match="opponent 'bad' returned actions of") as info:
        check_opponents(["bad"], CONFIG)
    assert what in str(info.value)
    out = tmp_path / "lib"
    assert bayeslab.main(["train", "--opponent-plugin", plugin, "--opponents", "vertical", "bad",
                          "--steps", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "opponent 'bad' returned actions of" in err[0]
    assert not out.exists() and not out.with_name("lib.checkpoints").exists()


def test_unknown_names_and_plugins_that_fail_to_import_are_one_line_exit_2(tmp_path, capsys):
    out = tmp_path / "lib"
    assert bayeslab.main(["train", "--opponents", "vertical", "diagonal", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown opponent policy 'diagonal'" in err[0]
    assert "--opponent-plugin" in err[0]
    broken = tmp_path / "broken.py"
    broken.write_text("import no_such_module_here\n")
    for command in (["demo"], ["record", "--opponent", "vertical", "--out",
                               str(tmp_path / "r.rrd")]):
        assert bayeslab.main([*command, "--opponent-plugin", str(broken)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "cannot load plugin" in err[0], err
    assert bayeslab.main(["train", "--opponents", "vertical", "vertical", "--out", str(out)]) == 2
    assert "named twice" in capsys.readouterr().err
    assert not any(tmp_path.glob("lib*")) and not (tmp_path / "r.rrd").exists()


def test_register_opponent_refuses_what_cannot_be_a_policy():
    class NoName(Opponent):
        pass

    class Slash(Opponent):
        name = "a/b"

    class Vertical(Opponent):
        name = "vertical"

    for cls, message in ((NoName, "needs a name"), (Slash, "needs a name"),
                         (Vertical, "already registered"), (int, "not a subclass")):
        with pytest.raises(ValueError, match=message):
            register_opponent(cls)


def test_a_reordered_library_plays_the_same_types_by_name(untrained_library):
    lib, _ = untrained_library
    names = lib.names[::-1]
    reordered = Library({n: lib.pairs[n] for n in names}, lib.world, lib.extras)
    assert reordered.names == names
    config = ExperimentConfig(runs=2, intervals=(3,), episodes=6, seed=5,
                              order=("clockwise", "vertical"), detectors=("oracle",))
    a = run_experiment(lib, config, progress=False)
    b = run_experiment(reordered, config, progress=False)
    # The same predators play, and the oracle (the true type's response) plays the same pairs.
    assert a.runs["3"]["oracle"]["episodic_reward"] == b.runs["3"]["oracle"][
        "episodic_reward"]
    assert a.opponents == lib.names and b.opponents == names


def test_the_paper_order_is_by_name_and_only_for_the_papers_four(untrained_library):
    lib, _ = untrained_library
    names = lib.names[::-1]
    reordered = Library({n: lib.pairs[n] for n in names}, lib.world, lib.extras)
    config = ExperimentConfig(runs=1, intervals=(10,), episodes=20, detectors=("oracle",))
    a = run_experiment(lib, config, progress=False).runs["10"]["oracle"]["episodic_reward"]
    b = run_experiment(reordered, config, progress=False).runs["10"]["oracle"][
        "episodic_reward"]
    assert a == b


def test_an_evaluate_its_library_cannot_play_is_refused(untrained_library):
    lib, _ = untrained_library
    alone = Library({"vertical": lib.pairs["vertical"]}, lib.world, lib.extras)
    with pytest.raises(ValueError, match="detection needs two or more"):
        run_experiment(alone, ExperimentConfig(runs=1, intervals=(2,), episodes=2),
                       progress=False)
    stranger = Library({"vertical": lib.pairs["vertical"], "ghost": lib.pairs["horizontal"]},
                       lib.world, lib.extras)
    with pytest.raises(ValueError, match="'ghost' is not a registered opponent"):
        run_experiment(stranger, ExperimentConfig(runs=1, intervals=(2,), episodes=2),
                       progress=False)


def test_reused_pairs_are_the_pairs_training_would_give(tmp_path):
    from tests.tiny import TINY

    one = train_library(TINY, opponents=["vertical"], progress=False)
    assert reusable(one, TINY, ["vertical", "horizontal"]) == ["vertical"]
    assert reusable(one, replace(TINY, seed=9), ["vertical"]) == []
    two = train_library(TINY, opponents=["vertical", "horizontal"], progress=False, reuse=one)
    assert two.pairs["vertical"] is one.pairs["vertical"]
    fresh = train_library(TINY, opponents=["horizontal", "vertical"], progress=False)
    for name in ("vertical", "horizontal"):
        a, b = two.pairs[name].state_dict(), fresh.pairs[name].state_dict()
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_pairs_are_reused_from_several_libraries_the_first_ones_first():
    from learning.train import reuse_from
    from tests.tiny import TINY

    one = train_library(TINY, opponents=["vertical"], progress=False)
    two = train_library(TINY, opponents=["horizontal", "vertical"], progress=False)
    both = reuse_from([one, two])
    assert both.names == ["vertical", "horizontal"]
    assert both.pairs["vertical"] is one.pairs["vertical"]
    assert both.pairs["horizontal"] is two.pairs["horizontal"]
    assert reusable(both, TINY, ["vertical", "horizontal"]) == ["vertical", "horizontal"]
    elsewhere = Library(two.pairs, replace(two.world, vision_radius=3.0))
    assert reuse_from([elsewhere, one]).names == ["vertical"]  # trained in another world


def test_a_tiny_five_type_library_with_the_plugin_trains_fits_and_reports_every_detector(
        tmp_path):
    from detection.detectors import DETECTORS
    from tests.tiny import TINY

    names = [*OPPONENT_NAMES, "ambush"]
    lib = train_library(TINY, opponents=names, progress=False, plugins=[AMBUSH], workers=2)
    assert lib.names == names
    fit_offline(lib, OfflineConfig(episodes=2, seed=1), progress=False)
    path = lib.save(tmp_path / "lib5")
    loaded = load_library(path)
    assert loaded.names == names
    config = ExperimentConfig(runs=1, intervals=(2,), episodes=4, seed=2,
                              opponent_plugins=(AMBUSH,))
    results = run_experiment(loaded, config, progress=False)
    assert set(results.results["2"]) == set(DETECTORS)
    assert results.config["opponent_plugins"] == (AMBUSH,)
    assert results.opponents == names
