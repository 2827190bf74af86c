"""What the online experiment measured (`detection.experiment.run_experiment`)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

Measures = dict[str, dict[str, dict[str, Any]]]
"""{block: {detector: {measure: value}}}; a block is an interval ("10") or "K steps"."""


@dataclass(frozen=True)
class ExperimentResults:
    """Every detector's measures in every block of runs, and the config that made them.

    `to_json()` gives the bytes of `bayeslab evaluate`'s results.json (every field but `runs`,
    which runs.csv holds: `detection.report.run_rows`), and `from_json` reads them back.
    """

    config: dict[str, Any]
    """The `ExperimentConfig`, as `dataclasses.asdict` gives it."""
    opponents: list[str]
    """The library's types, in order (the indices of beliefs and policies)."""
    results: Measures
    """The episode measures: accumulated, episodic and detection rewards and accuracies, and
    with novel opponents `novelty` (`detection.experiment.summarise`)."""
    steps: Measures
    """The step measures (`detection.step_metrics.step_summary`): per-step accuracy, switch
    latency, detection after a switch."""
    runs: Measures = field(default_factory=dict)
    """Every run's measures in run order, for confidence intervals and paired tests (empty in
    results read back from results.json)."""

    @property
    def blocks(self) -> list[str]:
        """The blocks of runs measured, in the config's order."""
        return list(self.results)

    @property
    def detectors(self) -> list[str]:
        """The detectors measured, in the config's order."""
        return list(self.config["detectors"])

    def to_dict(self) -> dict[str, Any]:
        """results.json's content: config, opponents, results and steps."""
        return {"config": self.config, "opponents": self.opponents, "results": self.results,
                "steps": self.steps}

    def to_json(self) -> str:
        """results.json's text, as `bayeslab evaluate` writes it."""
        return json.dumps(self.to_dict(), indent=1)

    @classmethod
    def from_json(cls, text: str) -> ExperimentResults:
        """The results of a results.json's text (without `runs`)."""
        data = json.loads(text)
        return cls(data["config"], data["opponents"], data["results"], data["steps"])
