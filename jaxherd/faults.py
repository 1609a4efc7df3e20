"""Fault-injection hooks, for the tests only: a process killed mid-write or mid-sweep.

Each hook is armed by an environment variable naming a marker file. The first
process to create the marker (:func:`claim`) fires the fault, once per marker,
so a rerun or a retried task then runs normally. Nothing else of jaxherd is
imported here: :mod:`jaxherd.io` and :mod:`jaxherd.executors` both use it.
"""

from __future__ import annotations

import fnmatch
import os
import signal

KILL_MID_WRITE_ENV = "JAXHERD_FAULT_KILL_MID_WRITE"
KILL_MATCH_ENV = "JAXHERD_FAULT_KILL_MATCH"
"""When the environment names a marker file in ``KILL_MID_WRITE_ENV``, the first
:func:`jaxherd.io.atomic_write` whose target name matches the glob
``KILL_MATCH_ENV`` (default ``*``) writes half of its first block, flushes it,
creates the marker and SIGKILLs its own process: a write killed mid-file."""
KILL_TASK_ENV = "JAXHERD_FAULT_KILL_ONCE"
"""When a Ray worker's environment names a marker file here, the first task that
starts in a process that has already run a chunk creates the marker and
SIGKILLs its own process, so Ray has to retry the task on a new worker."""


def claim(path: str) -> bool:
    """Create ``path`` if it does not exist yet; True if this call created it."""
    try:
        os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    return True


class _KillMidWrite:
    """A binary file whose first write stops half-way and SIGKILLs the process."""

    def __init__(self, f, marker: str):
        self._f, self._marker = f, marker

    def write(self, data):
        if not claim(self._marker):
            return self._f.write(data)
        data = bytes(data)
        self._f.write(data[: len(data) // 2])
        self._f.flush()
        os.kill(os.getpid(), signal.SIGKILL)

    def __getattr__(self, name):
        return getattr(self._f, name)


def kill_mid_write(f, name: str):
    """``f``, or where :data:`KILL_MID_WRITE_ENV` is armed for a target called ``name``,
    a wrapper of ``f`` whose first write is killed half-way."""
    marker = os.environ.get(KILL_MID_WRITE_ENV)
    if marker and fnmatch.fnmatchcase(name, os.environ.get(KILL_MATCH_ENV, "*")):
        return _KillMidWrite(f, marker)
    return f


def kill_task_once(chunks_run_here: int) -> None:
    """SIGKILL this process if :data:`KILL_TASK_ENV` is armed, it has already run a chunk
    (``chunks_run_here > 0``) and the marker was not claimed yet."""
    marker = os.environ.get(KILL_TASK_ENV)
    if marker and chunks_run_here and claim(marker):
        os.kill(os.getpid(), signal.SIGKILL)
