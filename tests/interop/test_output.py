"""Output folders: whole files with the umask's mode, one run at a time, --force removes only what
the command would write."""

import os
import subprocess
import sys

import pytest

from rhf_opt.errors import MissionError
from rhf_opt.interop._output import LOCK_NAME, Output, atomic_write_text, write_json


def test_files_get_the_mode_the_umask_gives(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        write_json(tmp_path / "b.json", {"k": 1})
    finally:
        os.umask(old)
    for name in ("a.txt", "b.json"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o644, name
    os.umask(0o077)
    try:
        atomic_write_text(tmp_path / "c.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "c.txt").stat().st_mode & 0o777 == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.json", "c.txt"]  # no temporary left


def test_a_second_run_into_a_held_folder_is_refused_naming_the_holder(tmp_path):
    with Output(tmp_path / "out", ("plan.json",), command="rhf-opt optimize"):
        assert (tmp_path / "out" / LOCK_NAME).is_file()
        with pytest.raises(MissionError, match=rf"in use by `rhf-opt optimize` \(pid {os.getpid()}"):
            with Output(tmp_path / "out", ("plan.json",), command="rhf-opt simulate"):
                pass
    assert not (tmp_path / "out" / LOCK_NAME).exists()  # released at the end
    with Output(tmp_path / "out", ("plan.json",)):  # and free again
        pass


def test_a_dead_runs_lock_is_taken_over(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    # a process that takes the lock and dies without releasing it (killed)
    code = (
        "import os, sys\n"
        "from rhf_opt.interop._output import Output\n"
        f"Output({str(out)!r}, (), command='killed').__enter__()\n"
        "os._exit(0)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    assert (out / LOCK_NAME).is_file()  # its lock file stays behind
    with Output(out, ()):  # but its lock went with the process
        pass


def test_force_removes_the_files_this_run_will_not_write_and_no_others(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    for name in ("plan.json", "trajectories.png", "mine.txt"):
        (out / name).write_text("old")
    with pytest.raises(MissionError, match="already holds plan.json, trajectories.png; pass --force"):
        Output(out, ("plan.json", "trajectories.png"))
    with Output(out, ("plan.json", "trajectories.png"), force=True, writes=("plan.json",)):
        pass
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt", "plan.json"]  # the stale figure is gone


def test_a_failed_run_leaves_no_empty_folder_it_created(tmp_path):
    with pytest.raises(RuntimeError):
        with Output(tmp_path / "new", ("a",)):
            raise RuntimeError("the work failed")
    assert not (tmp_path / "new").exists()
