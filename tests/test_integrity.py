"""What never happens to a user's work: repeated blocks, mixed resumes, folders another command
owns, and results a detector could game."""

from __future__ import annotations

import pytest

import bayeslab
from detection.experiment import ExperimentConfig


def test_a_repeated_interval_is_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_info:
        bayeslab.main(["evaluate", "--intervals", "10,4,10", "--runs", "1", "--out", str(out)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "interval 10 is given twice" in err[0]
    assert not out.exists()
    with pytest.raises(ValueError, match="interval 4 is given twice"):
        ExperimentConfig(intervals=(4, 4))
