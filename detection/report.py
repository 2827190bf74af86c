"""Table 1 of the paper beside ours, as Markdown."""

from __future__ import annotations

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
    lines = [
        f"# Table 1: accumulated reward over {results['config']['episodes']} episodes "
        f"(mean ± std over {runs} runs)",
        "",
        "| detector | " + " | ".join(f"{_label(i)}: ours | paper" for i in intervals) + " |",
        "|---|" + "---|---|" * len(intervals),
    ]
    for d in detectors:
        cells = []
        for i in intervals:
            r = per_interval[i][d]["accumulated_reward"]
            paper = PAPER_TABLE1.get(d, {}).get(i)
            cells.append(f"{r['mean']:.1f} ± {r['std']:.1f}")
            cells.append("—" if paper is None else f"{paper[0]:.1f} ± {paper[1]:.1f}")
        lines.append(f"| {d} | " + " | ".join(cells) + " |")
    lines += ["", "## Detection accuracy (argmax of the belief after each episode's update)", "",
              "| detector | " + " | ".join(_label(i) for i in intervals) + " |",
              "|---|" + "---|" * len(intervals)]
    for d in detectors:
        cells = [f"{per_interval[i][d]['detection_accuracy']['mean']:.3f} ± "
                 f"{per_interval[i][d]['detection_accuracy']['std']:.3f}" for i in intervals]
        lines.append(f"| {d} | " + " | ".join(cells) + " |")
    episodes = results["config"]["episodes"]
    lines += ["", "The paper's runs may not all have 100 episodes: its accumulated rewards grow "
              "with the interval as if a run held ten switches; ours hold "
              f"{episodes} episodes at every interval.", "",
              _order_rule(results["config"]), ""]
    if "steps" in results:
        lines += _step_table(results["steps"], intervals)
    return "\n".join(lines)


def _order_rule(config: dict) -> str:
    """Which order of predator policies the runs played, in one sentence."""
    if config.get("order"):
        return ("Every run switches between the policies in the order given "
                f"({', '.join(map(str, config['order']))}, cycled).")
    if config.get("switch_steps"):
        return ("The predators switch every "
                f"{config['switch_steps']} steps, in a seeded draw per run that never repeats "
                "a policy twice in a row.")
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
