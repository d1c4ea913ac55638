"""The interrupt contract: SIGINT and SIGTERM stop every long command, whole results are kept, the
exit code names the signal, and no worker process is left behind."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import ROOT

from rhf_opt import interrupts
from rhf_opt.flight import FlightSettings, montecarlo
from rhf_opt.interop import export_crazyswarm2
from rhf_opt.mission import load_mission

LEADER_FAILURE = ROOT / "problems" / "leader_failure.toml"


def test_a_stop_request_is_recorded_and_polled_not_raised():
    with interrupts.stop_requests(redeliver_sigterm=False):
        assert not interrupts.requested()
        signal.raise_signal(signal.SIGTERM)  # would end the process outside the block
        assert interrupts.received() == signal.SIGTERM and interrupts.requested()
        with pytest.raises(interrupts.Interrupted) as exc:
            interrupts.check()
        assert exc.value.signum == signal.SIGTERM and interrupts.EXIT_CODES[exc.value.signum] == 143
    assert not interrupts.requested()  # the block is closed: its handlers are gone


def test_an_export_stopped_between_drones_writes_nothing(run_folder, tmp_path):
    with interrupts.stop_requests(redeliver_sigterm=False):
        signal.raise_signal(signal.SIGINT)
        with pytest.raises(interrupts.Interrupted):
            export_crazyswarm2(run_folder, tmp_path / "cs2")
    assert not (tmp_path / "cs2").exists()


def test_a_stopped_monte_carlo_reports_the_runs_done(run_folder):
    mission = load_mission(run_folder / "mission.toml")
    with interrupts.stop_requests(redeliver_sigterm=False):
        signal.raise_signal(signal.SIGINT)  # before the first chunk: nothing flown, and said so
        res = montecarlo(mission, runs=50, settings=FlightSettings(batch=10))
    assert res.interrupted and res.interrupted_in == "scenarios"
    assert res.stats["runs_done"] == 0 and res.stats["runs"] == 50
    assert res.metrics["reorganize"]["success_rate"] == 0.0 and res.metrics["reorganize"]["ci95"] == [0.0, 1.0]


def test_ctrl_c_in_montecarlo_keeps_the_runs_done_and_exits_130(tmp_path):
    out = tmp_path / "mc"
    cmd = [sys.executable, "-m", "rhf_opt.cli", "montecarlo", str(LEADER_FAILURE), "--runs", "4000", "--batch", "100",
           "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    assert "no --plan given" in proc.stderr.readline()
    time.sleep(20.0)  # the baseline's fit and some chunks
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-2000:]
    res = json.loads((out / "montecarlo.json").read_text())
    assert res["interrupted"] is True and 0 <= res["runs_done"] < 4000 and res["runs_done"] % 100 == 0


def _sweep_spec(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(
        f'[sweep]\nmissions = ["{LEADER_FAILURE}"]\nplan = "fixed"\ncontrollers = ["rollout"]\n'
        'failures = ["none", "leader"]\nseeds = 2000\nchunk = 4\niterations = 5\n'
    )
    return spec


def _alive(pids, within: float) -> list[str]:
    """The command lines of the processes among ``pids`` still running after ``within`` s."""
    deadline = time.time() + within
    while True:
        running = []
        for pid in pids:
            try:
                state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
                if state != "Z":
                    running.append(open(f"/proc/{pid}/cmdline").read().replace("\0", " "))
            except OSError:
                pass
        if not running or time.time() > deadline:
            return running
        time.sleep(0.5)


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


@pytest.mark.slow
@pytest.mark.parametrize("signum, code, group", [(signal.SIGINT, 130, True), (signal.SIGTERM, 143, False)])
def test_a_signal_stops_a_sweep_keeps_its_chunks_and_leaves_no_worker(tmp_path, signum, code, group):
    spec, out = _sweep_spec(tmp_path), tmp_path / "sweep"
    cmd = [sys.executable, "-m", "rhf_opt.cli", "sweep", str(spec), "--out", str(out), "--workers", "2", "--quiet"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.time() + 240
    while len(list((out / "chunks").glob("*.json"))) < 5 and time.time() < deadline:
        time.sleep(1.0)
    workers = _children(proc.pid)
    (os.killpg(proc.pid, signum) if group else proc.send_signal(signum))
    t0 = time.time()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code and time.time() - t0 < 30, err[-2000:]
    assert "--resume" in err and "Traceback" not in err
    assert not _alive(workers, within=10.0)  # every worker ended with it
    kept = len(list((out / "chunks").glob("*.json")))
    assert 5 <= kept < 1000
