"""Figures draw on their own canvases: the caller's matplotlib backend and figures stay as they were."""

import subprocess
import sys


def test_drawing_a_run_keeps_the_callers_backend_and_figures(run_folder, tmp_path):
    code = f"""
import matplotlib
matplotlib.use("svg")
import matplotlib.pyplot as plt
mine = plt.figure()
import rhf_opt
rhf_opt.simulate  # the name that once switched the backend to Agg on first use
from rhf_opt.interop import plot_run, read_run
run = read_run({str(run_folder)!r})
files = plot_run(run.trajectories, __import__("pathlib").Path({str(tmp_path)!r}), run.mission, [3.0])
assert all(f.stat().st_size > 1000 for f in files)
print(matplotlib.get_backend(), plt.get_fignums() == [mine.number])
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["svg", "True"]
