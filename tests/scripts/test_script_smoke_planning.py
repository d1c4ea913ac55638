"""The optimizing scripts of scripts/ on their smallest setting (beside test_script_smoke.py, in a
file of their own so that the two run on both test workers). Marked slow: each runs a whole
`solve` (the search's generations and a fresh mission's compilation, 30-60 s), which keeps
`.ci/run` under its 15 minutes; `python -m pytest -q -m slow` runs them."""

from __future__ import annotations

import pytest
from conftest import ROOT
from test_script_smoke import run_case

CASES = {
    "bench_generalization": (
        ["bench_generalization.py", "--missions", "1", "--iterations", "2"],
        ["missions", "optimized_not_worse", "median_objective_ratio_vs_fixed", "per_mission"],
    ),
    "bench_stability": (
        ["bench_stability.py", str(ROOT / "problems" / "exp4_pentagon.toml"), "--seeds", "0", "--iterations", "2"],
        ["missions", "worst_max_over_min"],
    ),
    "bench_flights": (
        ["bench_flights.py", "--missions", str(ROOT / "problems" / "exp4_pentagon.toml"), "--controllers", "pd"]
        + ["--steps", "20", "--iterations", "2"],
        ["flights", "failed", "undetected_divergences"],
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_an_optimizing_script_runs_on_its_smallest_setting(name, tmp_path):
    run_case(CASES, name, tmp_path)
