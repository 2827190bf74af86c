"""Detection measured step by step: accuracy, switch latency, detection after a switch.

Pure functions of two (runs, S) integer arrays over a run's S = episodes x steps steps in
order: the detected type (the belief's argmax at that step; for an episode-level detector the
belief it holds during the episode) and the true type.
"""

from __future__ import annotations

import numpy as np


def segments(types: np.ndarray) -> list[tuple[int, int, int]]:
    """(run, start, end) of every segment of one type: it plays from step `start` until `end`
    (exclusive), a run's first segment included."""
    out = []
    for r, row in enumerate(types):
        starts = [0, *(np.flatnonzero(row[1:] != row[:-1]) + 1).tolist()]
        out += [(r, a, b) for a, b in zip(starts, [*starts[1:], len(row)], strict=True)]
    return out


def switched_segments(true: np.ndarray) -> list[tuple[int, int, int]]:
    """(run, start, end) of every segment that begins with a switch (`segments` without each
    run's first)."""
    return [(r, a, b) for r, a, b in segments(true) if a > 0]


def switch_latencies(detected: np.ndarray, true: np.ndarray) -> np.ndarray:
    """(n_switches,) float: for each switch, the steps from it until the detected type is the
    new one and stays so to the end of its segment; inf when it is not the new one at the
    segment's last step (never detected).

    Example: true [0 0 1 1 1 1], detected [0 0 0 1 0 1] -> the switch at step 2 is detected at
    step 5 (it was lost at step 4): latency 3.
    """
    out = []
    for r, start, end in switched_segments(true):
        wrong = np.flatnonzero(detected[r, start:end] != true[r, start])
        if not len(wrong):
            out.append(0.0)
        elif wrong[-1] == end - start - 1:
            out.append(np.inf)
        else:
            out.append(float(wrong[-1] + 1))
    return np.array(out)


def detection_after_switch(detected: np.ndarray, true: np.ndarray, horizon: int) -> np.ndarray:
    """(horizon,) the fraction of switches whose new type is detected d steps after the switch,
    d = 0..horizon-1, over the switches whose segment lasts that long (NaN where none does)."""
    hits = np.zeros(horizon)
    counts = np.zeros(horizon)
    for r, start, end in switched_segments(true):
        span = min(horizon, end - start)
        hits[:span] += detected[r, start:start + span] == true[r, start]
        counts[:span] += 1
    return np.divide(hits, counts, out=np.full(horizon, np.nan), where=counts > 0)


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def step_summary(detected: np.ndarray, true: np.ndarray, horizon: int) -> dict:
    """The JSON-ready step-level measures of one detector: per-step detection accuracy (mean
    and std over runs), switch latency (median and 90th percentile in steps, of the empirical
    distribution, counting a switch never detected as infinitely late: null when the quantile
    falls among those; the fraction never detected) and detection by step after a switch."""
    accuracy = (detected == true).mean(axis=1)
    latency = switch_latencies(detected, true)
    after = detection_after_switch(detected, true, horizon)
    # Quantiles of the empirical distribution, without interpolation (which is NaN next to
    # an infinite latency).
    median, p90 = (np.quantile(latency, q, method="inverted_cdf") if len(latency) else np.nan
                   for q in (0.5, 0.9))
    return {
        "step_detection_accuracy": {"mean": float(accuracy.mean()),
                                    "std": float(accuracy.std())},
        "switch_latency": {
            "median": _finite_or_none(median),
            "p90": _finite_or_none(p90),
            "never": float(np.isinf(latency).mean()) if len(latency) else None,
            "switches": len(latency)},
        "detection_after_switch": [None if np.isnan(x) else float(x) for x in after],
    }


def run_step_measures(detected: np.ndarray, true: np.ndarray) -> dict[str, list]:
    """Each run's step-level measures, for the per-run table: per-step detection accuracy, its
    switches, how many were never detected, and the median latency of those detected (None
    when none was)."""
    accuracy = (detected == true).mean(axis=1)
    switches, never, median = [], [], []
    for r in range(len(true)):
        latency = switch_latencies(detected[r:r + 1], true[r:r + 1])
        found = latency[np.isfinite(latency)]
        switches.append(len(latency))
        never.append(int(np.isinf(latency).sum()))
        median.append(float(np.median(found)) if len(found) else None)
    return {"step_detection_accuracy": accuracy.tolist(), "switches": switches,
            "switches_never_detected": never, "switch_latency_median": median}


def novelty_delays(flagged: np.ndarray, types: np.ndarray, n_types: int) -> np.ndarray:
    """(n_segments,) for every segment of an opponent outside the library (type index >=
    n_types), the units (episodes or steps) from its start until the first flagged one,
    counting that one (1: flagged at the end of the segment's first episode, or at its first
    step); inf when none of the segment is flagged.

    Example: types [0 0 4 4 4], flagged [0 0 0 1 1] -> one segment, flagged at its second
    unit: delay 2.
    """
    out = []
    for r, start, end in segments(types):
        if types[r, start] < n_types:
            continue
        hit = np.flatnonzero(flagged[r, start:end])
        out.append(float(hit[0] + 1) if len(hit) else np.inf)
    return np.array(out)


def novelty_summary(flagged: np.ndarray, types: np.ndarray, flagged_steps: np.ndarray,
                    types_steps: np.ndarray, n_types: int, *, step_level: bool) -> dict:
    """The JSON-ready novelty measures of one detector (`Detector.novel`) over its runs.

    false_alarm_rate: the fraction of the episodes of library types flagged at their end;
    delay_episodes: `novelty_delays` over episodes (median, 90th percentile, null when it falls
    among the segments never flagged, the fraction never flagged, and every segment's delay
    in increasing order, null for never); for a step-level detector also false_alarm_steps
    (the fraction of library-type steps flagged) and delay_steps, the same over steps.

    Args:
        flagged: (runs, episodes) the flag after every episode's update.
        types: (runs, episodes) the type ending every episode (index; >= n_types: novel).
        flagged_steps: (runs, S) the flag held at every step.
        types_steps: (runs, S) the type at every step.
    """
    def delays(values: np.ndarray) -> dict:
        median, p90 = (np.quantile(values, q, method="inverted_cdf") if len(values)
                       else np.nan for q in (0.5, 0.9))
        return {"median": _finite_or_none(median), "p90": _finite_or_none(p90),
                "never": float(np.isinf(values).mean()) if len(values) else None,
                "segments": len(values),
                "delays": [_finite_or_none(v) for v in np.sort(values)]}

    known = types < n_types
    out = {"false_alarm_rate": float(flagged[known].mean()) if known.any() else None,
           "delay_episodes": delays(novelty_delays(flagged, types, n_types))}
    if step_level:
        known_steps = types_steps < n_types
        out["false_alarm_steps"] = (float(flagged_steps[known_steps].mean())
                                    if known_steps.any() else None)
        out["delay_steps"] = delays(novelty_delays(flagged_steps, types_steps, n_types))
    return out
