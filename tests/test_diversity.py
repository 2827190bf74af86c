"""OMIS's diversity measure of the predator teams (`sim.diversity`, `bayeslab diversity`)."""

import json
import math

import numpy as np
import pytest

import bayeslab
import sim
from sim import diversity
from sim.opponents import register_team

PAPERS = ["vertical", "horizontal", "clockwise", "counterclockwise"]


def test_the_divergence_of_two_distributions_by_hand():
    p = np.array([0.5, 0.2, 0.1, 0.1, 0.1])
    q = np.array([0.1, 0.1, 0.2, 0.1, 0.5])
    # one state, one predator each: (n, S, 3, 5) with the three predators alike
    probs = np.stack([np.broadcast_to(x, (1, 3, 5)) for x in (p, q)])
    matrix = diversity.divergence_matrix(probs)
    by_hand = sum(a * math.log(a / b) for a, b in zip(p, q, strict=True))
    assert matrix[0, 1] == pytest.approx(by_hand, rel=1e-12)
    assert matrix[0, 0] == matrix[1, 1] == 0.0
    assert diversity.share_above(matrix, threshold=0.5) == (by_hand > 0.5) * 0.5 + (
        matrix[1, 0] > 0.5) * 0.5


def test_the_papers_teams_on_shared_states_are_seeded_and_diverse():
    view = diversity.shared_states(PAPERS, sim.DEFAULT_CONFIG, episodes=2, seed=4)
    assert view.positions.shape == (4 * 2 * sim.DEFAULT_CONFIG.episode_steps, 4, 2)
    again = diversity.shared_states(PAPERS, sim.DEFAULT_CONFIG, episodes=2, seed=4)
    assert again.positions.tobytes() == view.positions.tobytes()
    other = diversity.shared_states(PAPERS, sim.DEFAULT_CONFIG, episodes=2, seed=5)
    assert other.positions.tobytes() != view.positions.tobytes()
    probs = diversity.move_distributions(PAPERS, view, sim.DEFAULT_CONFIG)
    np.testing.assert_allclose(probs.sum(axis=-1), 1.0)
    matrix = diversity.divergence_matrix(probs)
    assert (np.diag(matrix) == 0).all() and (matrix[~np.eye(4, dtype=bool)] > 0).all()
    # vertical and horizontal close different axes first: they disagree most
    assert matrix[0, 1] == matrix[0].max()


@pytest.mark.usefixtures("forget_plugins")
def test_a_team_without_move_probabilities_is_named():
    register_team("opaque-team", lambda obs: np.zeros(obs.shape[:2], dtype=np.int64))
    view = diversity.shared_states(["vertical"], sim.DEFAULT_CONFIG, 1, 0)
    with pytest.raises(ValueError, match="'opaque-team' does not state"):
        diversity.move_distributions(["vertical", "opaque-team"], view, sim.DEFAULT_CONFIG)


def test_the_command_writes_the_matrix_and_refuses_a_single_team(tmp_path, capsys):
    out = tmp_path / "div"
    argv = ["diversity", "--opponents", *PAPERS, "--episodes", "2", "--seed", "1",
            "--out", str(out)]
    assert bayeslab.main(argv) == 0
    report = json.loads((out / "diversity.json").read_text())
    matrix = np.array(report["divergence"])
    assert report["opponents"] == PAPERS and matrix.shape == (4, 4)
    assert report["share_above_threshold"] == diversity.share_above(matrix)
    assert (out / "diversity.png").stat().st_size > 0
    capsys.readouterr()
    assert bayeslab.main(["diversity", "--opponents", "vertical", "--out",
                          str(tmp_path / "one")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "one").exists()
