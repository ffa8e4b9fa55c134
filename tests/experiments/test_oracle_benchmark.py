"""benchmarks/ks_extrapolation_oracle.py: trains on a grid over the whole range, scores on the
protocol's own sets."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from sparsepolicy.envs import KS_PARAMETERS
from sparsepolicy.experiments.evaluate import evaluate_run, evaluation_sets

SCRIPT = Path(__file__).parents[2] / "benchmarks" / "ks_extrapolation_oracle.py"


def _script():
    spec = importlib.util.spec_from_file_location("ks_extrapolation_oracle", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_covering_grid_spans_the_whole_range_and_bad_steps_are_refused():
    script = _script()
    grid = np.array(script.covering_parameters(0.025).grid[0])
    assert len(grid) == 21 and grid[0] == -0.25 and grid[-1] == 0.25
    assert np.allclose(np.diff(grid), 0.025)
    extrapolation = evaluation_sets(KS_PARAMETERS, 4)["extrapolation"][:, 0]
    assert np.abs(grid[:, None] - extrapolation).min(axis=0).max() <= 0.0125
    for step in (0.0, 0.3, 0.03):
        with pytest.raises(ValueError, match="--step"):
            script.covering_parameters(step)


def test_it_trains_on_the_covering_grid_and_scores_on_the_protocol_sets(tmp_path, capsys):
    run_dir = tmp_path / "run"
    rows = _script().main(
        ["--preset", "smoke", "--episodes", "16", "--step", "0.125", "--out", str(run_dir)]
    )
    out = capsys.readouterr().out
    assert "training grid (-0.25, -0.125, 0.0, 0.125, 0.25)" in out
    assert [r["policy"] for r in rows] == ["selected", "final"]
    # the run's PDE is the covering one: its own extrapolation set lies beyond |mu| = 0.25
    own = [r for r in evaluate_run(run_dir) if r["set"] == "extrapolation"]
    assert own and min(abs(float(r["mu"])) for r in own) > 0.25  # "mu" is text
    # and it scores at the protocol's extrapolation parameters (smoke: 2 of them), with the
    # same resets as the run's own evaluation there
    mu = evaluation_sets(KS_PARAMETERS, 2)["extrapolation"]
    at_mu = [r for r in evaluate_run(run_dir, mu=mu) if r["noise"] == 0.0]
    assert rows[1]["per_mu"] == pytest.approx([r["c1"] for r in at_mu], rel=1e-12)
