"""Table 1 of the paper beside ours, as Markdown."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from statistics import NormalDist

from detection.schedule import PAPER_ORDER

PAPER_TABLE1 = {
    "bpr-plus": {"4": (-103.9, 73.6), "8": (190.9, 112.3), "10": (376.1, 104.5),
                 "12": (563.4, 106.0)},
    "deep-bpr-plus": {"4": (-33.4, 89.4), "8": (326.5, 88.8), "10": (524.2, 96.8),
                      "12": (728.8, 93.1)},
    "bayes-tomop": {"4": (-171.6, 108.1), "8": (-16.1, 216.9), "10": (146.8, 237.9),
                    "12": (302.7, 262.6)},
    "bayes-lab": {"4": (23.9, 81.0), "8": (422.3, 82.5), "10": (604.3, 96.4),
                  "12": (793.1, 90.5)},
    "bayes-lab-a": {"4": (131.8, 58.2), "8": (494.1, 74.8), "10": (691.6, 75.9),
                    "12": (875.7, 74.6)},
}
"""Accumulated reward, mean ± std over 500 runs (paper, Table 1), by switching interval."""


def table1(results: dict) -> str:
    """Markdown: accumulated reward and detection accuracy per detector and interval, with the
    paper's accumulated reward beside ours where it reports one."""
    per_interval = results["results"]
    intervals = sorted(per_interval, key=block_order)
    detectors = list(per_interval[intervals[0]])
    runs = results["config"]["runs"]
    segments = results["config"].get("segments")
    length = (f"{segments} switching segments a run ({segments} x interval episodes)"
              if segments else f"{results['config']['episodes']} episodes")
    lines = [
        f"# Table 1: accumulated reward over {length} "
        f"(mean ± std over {runs} runs [95% confidence interval of the mean])",
        "",
        "| detector | " + " | ".join(f"{_label(i)}: ours | paper" for i in intervals) + " |",
        "|---|" + "---|---|" * len(intervals),
    ]
    for d in detectors:
        cells = []
        for i in intervals:
            r = per_interval[i][d]["accumulated_reward"]
            paper = PAPER_TABLE1.get(d, {}).get(i)
            cells.append(f"{r['mean']:.1f} ± {r['std']:.1f}{_ci(r, runs, '.1f')}")
            cells.append("—" if paper is None else f"{paper[0]:.1f} ± {paper[1]:.1f}")
        lines.append(f"| {d} | " + " | ".join(cells) + " |")
    lines += ["", "## Detection accuracy (argmax of the belief after each episode's update)", "",
              "| detector | " + " | ".join(_label(i) for i in intervals) + " |",
              "|---|" + "---|" * len(intervals)]
    for d in detectors:
        cells = []
        for i in intervals:
            r = per_interval[i][d]["detection_accuracy"]
            cells.append(f"{r['mean']:.3f} ± {r['std']:.3f}{_ci(r, runs, '.3f')}")
        lines.append(f"| {d} | " + " | ".join(cells) + " |")
    lines += ["", _length_rule(results["config"]), "",
              _order_rule(results["config"], results.get("opponents", PAPER_ORDER)), ""]
    if "steps" in results:
        lines += _step_table(results["steps"], intervals)
    if results["config"].get("novel"):
        lines += _novelty_table(per_interval, intervals, results["config"]["novel"])
    return "\n".join(lines)


SOON_EPISODES, SOON_STEPS = 3, 50
"""The novelty delays table1.md counts as soon: within 3 episodes, and within 50 steps."""


def _novelty_table(per_interval: dict, intervals: list[str], novel: Sequence[str]) -> list[str]:
    """Markdown: every detector's false alarms and novelty detection delays."""
    def delay(d: dict, within: int) -> str:
        if not d["segments"]:
            return "—"
        show = [("never" if d[q] is None else f"{d[q]:g}") for q in ("median", "p90")]
        soon = sum(v is not None and v <= within for v in d["delays"]) / d["segments"]
        return f"{' / '.join(show)} ({soon:.2f} within {within}, {d['never']:.2f} never)"

    lines = ["## Opponents the library has never met",
             "",
             f"The schedules mix in {', '.join(novel)}; a segment of one is detected when the "
             "detector flags \"none of these\" (`Detector.novel`). False alarms: the fraction "
             "of the library's types' episodes flagged at their end (and of their steps, for "
             "step-level detectors); delay: episodes (steps) from a novel segment's start to "
             "the first flag, counting the flagged one, median / 90th percentile, the fraction "
             f"of segments flagged within {SOON_EPISODES} episodes ({SOON_STEPS} steps) and "
             "the fraction never flagged. Detectors that never flag show no alarms and never "
             "detect.",
             "",
             "| detector | " + " | ".join(f"{_label(i)}: false alarms | delay, episodes | "
                                          "delay, steps" for i in intervals) + " |",
             "|---|" + "---|---|---|" * len(intervals)]
    for d in per_interval[intervals[0]]:
        cells = []
        for i in intervals:
            n = per_interval[i][d]["novelty"]
            alarms = _rate(n["false_alarm_rate"])
            if "false_alarm_steps" in n:
                alarms += f" ({_rate(n['false_alarm_steps'])} of steps)"
            cells += [alarms, delay(n["delay_episodes"], SOON_EPISODES),
                      delay(n["delay_steps"], SOON_STEPS) if "delay_steps" in n else "—"]
        lines.append(f"| {d} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _rate(value: float | None) -> str:
    """A rate's cell: "—" where there was nothing to count (no library type ever played)."""
    return "—" if value is None else f"{value:.3f}"


def _ci(measure: dict, runs: int, form: str) -> str:
    """ " [lo, hi]": the 95% confidence interval of a mean ± std cell (none under 3 runs)."""
    ci = confidence_interval(measure["mean"], measure["std"], runs)
    return "" if ci is None else f" [{ci[0]:{form}}, {ci[1]:{form}}]"


def _length_rule(config: dict) -> str:
    """How long our runs are, and which reading of the paper's run length that matches."""
    if config.get("segments"):
        return (f"Our runs hold {config['segments']} switching segments, {config['segments']} x "
                "interval episodes: the reading under which the paper's accumulated rewards "
                "grow with the interval, as its Table 1's do (a run of ten switches).")
    return (f"Our runs hold {config['episodes']} episodes at every interval. The paper's "
            "accumulated rewards grow with the interval as if its runs held ten switching "
            "segments (10 x interval episodes); `bayeslab evaluate --segments 10` plays runs "
            "of that length, to compare with the paper's column like for like.")


def _order_rule(config: dict, opponents: Sequence[str]) -> str:
    """Which order of predator policies the runs played, in one sentence."""
    if config.get("order"):
        return ("Every run switches between the policies in the order given "
                f"({', '.join(map(str, config['order']))}, cycled).")
    if config.get("switch_steps"):
        return ("The predators switch every "
                f"{config['switch_steps']} steps, in a seeded draw per run that never repeats "
                "a policy twice in a row.")
    if sorted(opponents) != sorted(set(PAPER_ORDER)):
        return (f"The library's {len(opponents)} types ({', '.join(opponents)}) switch in a "
                "seeded draw per run that never repeats a policy twice in a row.")
    return ("Interval 10 plays the paper's switching order (section 4.3: tau_2, tau_3, tau_1, "
            "tau_3, tau_4, tau_1, tau_4, tau_1, tau_3, tau_1); the other intervals a seeded draw "
            "per run that never repeats a policy twice in a row.")


def block_order(key: str) -> tuple[int, int]:
    """Intervals in increasing order, then the blocks that switch every K steps."""
    return (0, int(key)) if key.isdigit() else (1, int(key.split()[0]))


def _label(key: str) -> str:
    return f"interval {key}" if key.isdigit() else f"switch every {key}"


def _step_table(steps: dict, blocks: list[str]) -> list[str]:
    def latency(x: float | None) -> str:
        return "never" if x is None else f"{x:.0f}"

    lines = ["## Detection step by step", "",
             "Per-step detection accuracy (the argmax of the belief the detector holds at each "
             "step is the true type; an episode-level detector holds one belief through the "
             "episode) and switch latency: the steps from a switch until the argmax is the new "
             "type for the rest of that segment, median / 90th percentile (\"never\" when the "
             "quantile falls among the switches never detected), with the fraction never "
             "detected.", "",
             "| detector | " + " | ".join(f"{_label(b)}: accuracy | latency | never"
                                         for b in blocks) + " |",
             "|---|" + "---|---|---|" * len(blocks)]
    for d in steps[blocks[0]]:
        cells = []
        for b in blocks:
            r = steps[b][d]
            lat = r["switch_latency"]
            cells += [f"{r['step_detection_accuracy']['mean']:.3f}",
                      f"{latency(lat['median'])} / {latency(lat['p90'])}",
                      "—" if lat["never"] is None else f"{lat['never']:.2f}"]
        lines.append(f"| {d} | " + " | ".join(cells) + " |")
    return [*lines, ""]


RUN_COLUMNS = ("block", "detector", "run", "accumulated_reward", "detection_accuracy",
               "response_accuracy", "step_detection_accuracy", "switches",
               "switches_never_detected", "switch_latency_median")
"""The per-run table's columns: one row per block (interval), detector and run."""


def run_rows(runs: dict) -> str:
    """CSV of every run's measures (`run_experiment(...).runs`), one row per block,
    detector and run, for confidence intervals and paired tests between detectors (the
    detectors of one run meet the same layouts and schedule). An empty cell: no latency (no
    switch detected in that run)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(RUN_COLUMNS)
    for block in sorted(runs, key=block_order):
        for detector, measures in runs[block].items():
            for r in range(len(measures["accumulated_reward"])):
                writer.writerow([block, detector, r] + [
                    "" if measures[c][r] is None else measures[c][r] for c in RUN_COLUMNS[3:]])
    return out.getvalue()


def t_quantile(p: float, df: int) -> float:
    """Student's t quantile by the Cornish-Fisher expansion about the normal quantile z
    (Abramowitz and Stegun 26.7.5), exact in closed form for df 1 and 2. At p = 0.975 it gives
    3.179 for df 3 (exact 3.182), 2.5703 for df 5 (2.5706) and is within 2e-5 from df 9 on."""
    if df == 1:
        return math.tan(math.pi * (p - 0.5))
    if df == 2:
        return (2 * p - 1) / math.sqrt(2 * p * (1 - p))
    z = NormalDist().inv_cdf(p)
    g1 = (z ** 3 + z) / 4
    g2 = (5 * z ** 5 + 16 * z ** 3 + 3 * z) / 96
    g3 = (3 * z ** 7 + 19 * z ** 5 + 17 * z ** 3 - 15 * z) / 384
    g4 = (79 * z ** 9 + 776 * z ** 7 + 1482 * z ** 5 - 1920 * z ** 3 - 945 * z) / 92160
    return z + g1 / df + g2 / df ** 2 + g3 / df ** 3 + g4 / df ** 4


def confidence_interval(mean: float, std: float, runs: int) -> tuple[float, float] | None:
    """The 95% confidence interval of a mean over `runs` runs whose population std (ddof 0,
    as results.json stores it) is `std`: mean ± t_{0.975, n-1} std / sqrt(n - 1); None for
    fewer than 3 runs. `mean` and `std` may be arrays."""
    if runs < 3:
        return None
    half = t_quantile(0.975, runs - 1) * std / math.sqrt(runs - 1)
    return mean - half, mean + half
