"""The online experiment's figures (viz.figures): per-episode figures for every block, every
detector visible, legends outside the data, and the bands' numbers."""

import matplotlib.collections
import numpy as np
import pytest
from matplotlib.colors import to_rgba

from detection.detectors import DETECTORS
from detection.report import confidence_interval
from learning.infra.processes import worker_pool
from viz import figures

NAMES = ("oracle", "deep-bpr-plus", "bayes-lab-a-all", "bpr-plus", "ideal-observer")
RUNS, EPISODES = 5, 12
PNG = b"\x89PNG\r\n\x1a\n"


def _results(blocks=("4", "10")) -> dict:
    """results.json's shape (`detection.experiment.run_experiment`), made up by hand."""
    rng = np.random.default_rng(7)
    results, steps = {}, {}
    for block in blocks:
        results[block], steps[block] = {}, {}
        for name in NAMES:
            reward = rng.normal(0.0, 10.0, EPISODES)
            detection = rng.integers(0, RUNS + 1, EPISODES) / RUNS  # a fraction of the runs
            results[block][name] = {
                "accumulated_reward": {"mean": float(reward.sum()), "std": 20.0},
                "detection_accuracy": {"mean": float(detection.mean()), "std": 0.2},
                "response_accuracy": {"mean": 0.5, "std": 0.1},
                "episodic_reward": reward.tolist(), "episodic_detection": detection.tolist()}
            steps[block][name] = {"detection_after_switch": [0.0, 0.4, None, 1.0]}
    return {"config": {"runs": RUNS, "episodes": EPISODES, "intervals": [4, 10]},
            "results": results, "steps": steps}


def _all_figures(results: dict):
    yield from (figures.build_episode_figure(n, results["results"][b], b, RUNS)
                for b in results["results"] for n in (8, 9, 10))
    yield figures.build_interval_figure(results, ["4", "10"])
    yield figures.build_switch_figure(results["steps"]["10"], "10")


def test_every_block_gets_its_per_episode_figures_and_all_are_returned(tmp_path):
    written = figures.online_figures(_results(("4", "10", "6 steps")), tmp_path)
    assert [p.name for p in written] == [
        "figure8_interval4.png", "figure9_interval4.png", "figure10_interval4.png",
        "figure8.png", "figure9.png", "figure10.png",  # interval 10: the paper's names
        "figure8_steps6.png", "figure9_steps6.png", "figure10_steps6.png",
        "figure11.png", "figure12.png"]
    assert sorted(written) == sorted(tmp_path.glob("figure*.png"))  # bayeslab's output glob
    for path in written:
        assert path.read_bytes()[:8] == PNG


def test_figures_drawn_in_worker_processes_are_the_same_files(tmp_path):
    # `bayeslab evaluate --workers N` draws them in its shards' processes; a plugin detector
    # the workers have not registered keeps the colour this process gives it.
    results = _results(("10",))
    for block in results["results"].values():
        block["zz-plugin"], block["aa-plugin"] = block.pop("oracle"), block.pop("bpr-plus")
    here = figures.online_figures(results, tmp_path / "here")  # both unknown: aa, then zz
    with worker_pool(1) as pool:
        DETECTORS["zz-plugin"] = DETECTORS["oracle"]  # registered in this process only
        try:
            there = figures.online_figures(results, tmp_path / "there", pool=pool)
            registered = figures.online_figures(results, tmp_path / "registered")
        finally:
            del DETECTORS["zz-plugin"]
    assert [p.name for p in there] == [p.name for p in here]
    assert [p.read_bytes() for p in there] == [p.read_bytes() for p in registered]
    assert [p.read_bytes() for p in there] != [p.read_bytes() for p in here]


def test_a_single_interval_gets_figures_8_to_10_too(tmp_path):
    written = figures.online_figures(_results(("4",)), tmp_path)
    assert {"figure8_interval4.png", "figure9_interval4.png",
            "figure10_interval4.png"} <= {p.name for p in written}


def test_legends_lie_outside_every_panel():
    for fig in _all_figures(_results()):
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend())]
        assert legends, fig.get_suptitle()
        for legend in legends:
            box = legend.get_window_extent(renderer)
            for ax in fig.axes:
                assert not box.overlaps(ax.get_window_extent(renderer)), fig.get_suptitle()
        figures.plt.close(fig)


def test_every_detector_has_its_own_panel_in_figures_8_to_10():
    results = _results()
    styles = figures.detector_styles(NAMES)
    for n in (8, 9, 10):
        fig = figures.build_episode_figure(n, results["results"]["4"], "4", RUNS)
        assert [ax.get_title() for ax in fig.axes] == list(NAMES)
        for ax, name in zip(fig.axes, NAMES, strict=True):
            own = [line for line in ax.get_lines() if line.get_zorder() == 3]
            assert len(own) == 1  # on top of the other detectors' grey lines
            assert to_rgba(own[0].get_color()) == to_rgba(styles[name][0])
            assert own[0].get_linestyle() == styles[name][1]
            assert np.allclose(own[0].get_ydata(), np.cumsum(
                results["results"]["4"][name]["episodic_reward"]) if n == 9 else
                results["results"]["4"][name]["episodic_reward" if n == 8 else
                                              "episodic_detection"])
        figures.plt.close(fig)


def test_every_detector_has_a_distinct_colour_and_line_style_the_same_in_every_figure():
    every = [*DETECTORS, "a-plugin-detector", "another-plugin"]
    styles = figures.detector_styles(every)
    assert len({(to_rgba(c), ls) for c, ls in styles.values()}) == len(every)
    assert figures.detector_styles(NAMES[::-1]) == {n: styles[n] for n in NAMES[::-1]}

    results = _results()
    fig = figures.build_interval_figure(results, ["4", "10"])
    assert [c.get_label() for c in fig.axes[0].containers] == list(NAMES)
    for ax in fig.axes:  # detection accuracy, accumulated reward: the same styles
        drawn = [(to_rgba(c.lines[0].get_color()), c.lines[0].get_linestyle())
                 for c in ax.containers]
        assert drawn == [(to_rgba(styles[n][0]), styles[n][1]) for n in NAMES]
    fig = figures.build_switch_figure(results["steps"]["10"], "10")
    drawn = [(line.get_label(), line.get_color(), line.get_linestyle())
             for line in fig.axes[0].get_lines()]
    assert drawn == [(n, *styles[n]) for n in NAMES]


def test_wilson_interval_by_hand():
    # z = 1.959964, z^2 = 3.841459. 5 of 10: centre (0.5 + 0.192073) / 1.384146 = 0.5,
    # half 1.959964 / 1.384146 * sqrt(0.025 + 0.009604) = 1.416010 * 0.186021 = 0.263408.
    lo, hi = figures.wilson_interval(0.5, 10)
    assert (lo, hi) == (pytest.approx(0.236592, abs=1e-5), pytest.approx(0.763408, abs=1e-5))
    # 0 of 10: centre 0.192073 / 1.384146 = 0.138766 = half (sqrt(0.009604) * 1.416010).
    lo, hi = figures.wilson_interval(0.0, 10)
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(0.277532, abs=1e-5)
    # 4 of 4: z^2/n = 0.960365; centre 1.480182 / 1.960365 = 0.755057, half
    # 1.959964 / 1.960365 * sqrt(3.841459 / 64) = 0.999795 * 0.244996 = 0.244946.
    lo, hi = figures.wilson_interval(np.array([1.0, 0.5]), 4)
    assert lo[0] == pytest.approx(0.510110, abs=1e-5) and hi[0] == pytest.approx(1.0)
    assert lo[1] == pytest.approx(1 - hi[1])  # symmetric about a half
    with pytest.raises(ValueError):
        figures.wilson_interval(0.5, 0)


def test_bands_come_only_from_what_results_json_stores():
    per_detector = _results()["results"]["10"]
    fig = figures.build_episode_figure(10, per_detector, "10", RUNS)
    for ax, name in zip(fig.axes, NAMES, strict=True):
        bands = [c for c in ax.collections if isinstance(c, matplotlib.collections.PolyCollection)]
        assert len(bands) == 1
        y = bands[0].get_paths()[0].vertices[:, 1]
        lo, hi = figures.wilson_interval(per_detector[name]["episodic_detection"], RUNS)
        assert y.min() == pytest.approx(lo.min()) and y.max() == pytest.approx(hi.max())
    assert "Wilson" in fig.get_suptitle()

    fig = figures.build_episode_figure(9, per_detector, "10", RUNS)
    for ax, name in zip(fig.axes, NAMES, strict=True):
        (bar,) = ax.containers  # one bar at the last episode, no band by episode
        (segment,) = bar.lines[2][0].get_segments()
        total = per_detector[name]["accumulated_reward"]
        assert np.allclose(segment, [[EPISODES, c] for c in confidence_interval(
            total["mean"], total["std"], RUNS)])

    fig = figures.build_episode_figure(8, per_detector, "10", RUNS)
    assert not any(ax.collections or ax.containers for ax in fig.axes)
    assert "no band" in fig.get_suptitle()
    figures.plt.close("all")


def test_every_runs_rewards_give_figures_8_and_9_their_bands():
    """Three runs whose rewards at an episode are 1, 2 and 6: mean 3, std (ddof 0) sqrt(14/3),
    so the 95% interval is 3 ± t_{0.975, 2} sqrt(14/3) / sqrt(2) (t_{0.975, 2} = 4.303)."""
    per_detector = _results()["results"]["10"]
    rewards = np.tile([[1.0], [2.0], [6.0]], (1, EPISODES))
    per_run = {name: {"episodic_reward": rewards.tolist()} for name in NAMES}
    for number, mean, spread in ((8, 3.0, [1.0, 2.0, 6.0]),
                                 (9, 3.0 * EPISODES, [EPISODES, 2 * EPISODES, 6 * EPISODES])):
        fig = figures.build_episode_figure(number, per_detector, "10", 3, per_run)
        lo, hi = confidence_interval(mean, float(np.std(spread)), 3)
        assert hi - mean == pytest.approx(4.303 * np.std(spread) / np.sqrt(2), rel=5e-3)
        for ax in fig.axes:
            (band,) = [c for c in ax.collections
                       if isinstance(c, matplotlib.collections.PolyCollection)]
            y = band.get_paths()[0].vertices[:, 1]
            assert y.max() == pytest.approx(hi) and y.min() <= lo + 1e-9
        assert "confidence interval" in fig.get_suptitle()
    figures.plt.close("all")


def test_t_quantiles_against_the_tables():
    from detection.report import t_quantile

    for df, table in ((1, 12.706), (2, 4.303), (3, 3.182), (4, 2.776), (9, 2.262), (29, 2.045),
                      (499, 1.965)):
        assert t_quantile(0.975, df) == pytest.approx(table, abs=4e-3)
