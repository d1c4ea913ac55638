"""Output folders as every command uses them: checked before any work, held by one run at a time,
written whole, with the modes a lab's shared folder expects.

* :func:`check_output` refuses a folder before any work starts: it is a file, cannot be
  written, or already holds a file the command would write (unless ``force``).
* :class:`Output` holds a folder for one run: an exclusive lock on a lock file in it (``flock``,
  which the OS releases when the process dies: a dead run's lock is taken over), its pid and
  command written inside, the file removed at the end; a second run into the same folder is
  refused naming the holder. With ``force`` it removes the
  files the command would write but will not write this time (the figures of a ``--no-figures``
  run), and no others, so nothing stale stands beside a new result.
* :func:`atomic_write_text` / :func:`atomic_write_bytes` write to a temporary name and rename:
  a reader, or a run killed mid-write, sees the old file or the new one, never half of one. Files
  get the mode the process's umask gives a new file (0644 under 022), not the temporary file's
  private 0600.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import tempfile
import time
from pathlib import Path

import numpy as np

from ..errors import MissionError

#: The lock file a run keeps in the folder it writes.
LOCK_NAME = ".rhf-opt.lock"


def check_output(out, *, force: bool = False, files=()) -> Path:
    """Refuse ``out`` before any work is done: it is a file, lies under a file, cannot be
    written, or already holds one of ``files`` (unless ``force``)."""
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise MissionError(f"--out {path}: exists and is not a folder")
    clash = [f for f in files if (path / f).exists()]
    if clash and not force:
        raise MissionError(f"--out {path}: already holds {', '.join(clash)}; pass --force to overwrite")
    base = path
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise MissionError(f"--out {path}: {base} is a file, not a folder")
    if not os.access(base, os.W_OK | os.X_OK):
        raise MissionError(f"--out {path}: {base} is not writable")
    return path


def prepare_output(out, *, force: bool = False, files=()) -> Path:
    """:func:`check_output`, then create the folder (unheld: see :class:`Output`)."""
    path = check_output(out, force=force, files=files)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MissionError(f"--out {path}: cannot create the folder ({exc.strerror})") from None
    return path


class Output:
    """One run's hold on its output folder (a context manager; see the module doc).

    Args:
        out: the folder (created if needed).
        files: every file the command may write there (checked against ``force``).
        force: overwrite; the files of ``files`` not in ``writes`` are removed when the hold
            starts.
        writes: the files this run will write (default: all of ``files``).
        command: names the holder in a second run's error.
    """

    def __init__(self, out, files=(), *, force: bool = False, writes=None, command: str = "rhf-opt"):
        self.path = check_output(out, force=force, files=files)
        self.files, self.force, self.command = tuple(files), force, command
        self.writes = set(self.files if writes is None else writes)
        self._fd: int | None = None
        self._created = False

    def __enter__(self) -> Path:
        self._created = not self.path.exists()
        prepare_output(self.path, force=self.force)
        self._fd = _acquire(self.path / LOCK_NAME, self.command)
        if self.force:
            for name in set(self.files) - self.writes:
                with contextlib.suppress(FileNotFoundError, IsADirectoryError):
                    (self.path / name).unlink()
        return self.path

    def __exit__(self, kind, value, traceback) -> None:
        if self._fd is not None:
            _release(self.path / LOCK_NAME, self._fd)
            self._fd = None
        if kind is not None and self._created:  # a run that failed leaves no empty folder behind
            with contextlib.suppress(OSError):
                self.path.rmdir()


def _acquire(lock: Path, command: str) -> int:
    """Hold the lock file: an exclusive ``flock`` on it, kept until :func:`_release` (the OS drops
    it when the process dies, so a dead run's lock is free again). Refuses naming a live holder."""
    for _ in range(10):
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, _mode())
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            since = time.strftime("%H:%M:%S", time.localtime(holder.get("since", 0)))
            raise MissionError(
                f"--out {lock.parent}: in use by `{holder.get('command', 'rhf-opt')}` (pid {holder.get('pid', '?')}, "
                f"since {since}); wait for it or choose another folder"
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if not same:  # the holder released (and removed) it between our open and our lock
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        info = {"pid": os.getpid(), "host": socket.gethostname(), "command": command, "since": time.time()}
        os.write(fd, json.dumps(info).encode())
        return fd
    raise MissionError(f"--out {lock.parent}: cannot take {LOCK_NAME} (other runs keep taking it)")


def _release(lock: Path, fd: int) -> None:
    lock.unlink(missing_ok=True)  # before unlocking: a waiter then sees a new file, not this one
    os.close(fd)


def _holder(fd: int) -> dict:
    """What a lock file says of its holder ({} while it is being written)."""
    try:
        data = json.loads(os.pread(fd, 4096, 0) or b"{}")
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _mode() -> int:
    """The mode a new file gets under this process's umask (read without changing it where the
    OS tells it: /proc on Linux)."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return 0o666 & ~int(line.split()[1], 8)
    mask = os.umask(0o022)  # elsewhere: set and restore (at once; this process's own files only)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, then rename it over ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, _mode())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path, text: str) -> None:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8."""
    atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path, data) -> None:
    """``data`` as indented JSON (NaN refused), written atomically."""
    atomic_write_text(path, json.dumps(data, indent=2, allow_nan=False, default=_jsonable) + "\n")


def _jsonable(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serializable: {type(x).__name__}")
