import re
import sys

import jax
import pytest
from conftest import ROOT


def _bench():
    """The rollout benchmark's module (its mission, plan and NumPy loop)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_rollout", ROOT / "scripts" / "bench_rollout.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_the_benchmark_stops_on_bad_arguments_with_a_message_not_a_traceback(monkeypatch, capsys):
    bench = _bench()
    cases = [
        (["--steps", "1000"], "--steps 1000: .*route.speed: the route is 43.5 m long"),
        (["--threads", "0"], "argument --threads: must be at least 1, got 0"),
    ]
    if jax.device_count() >= 2:  # the batch is split over the devices: an odd one cannot be
        cases.append((["--batch", "257"], "--batch 257: must be a multiple of the [0-9]+ local devices"))
    for args, message in cases:
        monkeypatch.setattr(sys, "argv", ["bench_rollout.py", *args])
        with pytest.raises(SystemExit) as stopped:
            bench.main()
        assert stopped.value.code == 2, args
        assert re.search("bench_rollout.py: error: " + message, capsys.readouterr().err), args


def _script(name):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_scaling_benchmarks_missions_load_at_every_size():
    from rhf_opt.mission import mission_from_dict

    bench = _script("bench_scaling")
    for n in (10, 25, 50, 100, 200, 500):
        assert mission_from_dict(bench.lattice_mission(n)).n == n


@pytest.mark.slow
def test_the_maps_benchmark_reports_its_keys(monkeypatch, capsys):
    import json

    bench = _script("bench_maps")
    monkeypatch.setattr(sys, "argv", ["bench_maps.py", "--points", "20000"])
    bench.main()
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert 15_000 < out["points"] < 30_000 and len(out["grid_shape"]) == 3
    for key in ("grid_mb", "build_s", "rollout_fwd_ratio_vs_analytic", "hard_check_s"):
        assert out[key] > 0, key
