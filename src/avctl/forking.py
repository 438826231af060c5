"""Work in a forked child beside the parent: where a second core pays for it, and a fork is safe;
or to contain a native library's crash.

Used for a first run's compilation (:mod:`avctl.sim.warmup`) and for drawing a run's figures
(:mod:`avctl.report.figures`): the child inherits everything imported and computed so far, and
leaves at once when done (no exit handlers, no flushing the parent's buffers). And for CommonRoad's
solution checker (:func:`contained`), which can die of a segmentation fault in its road-boundary
construction on a lanelet network that it otherwise reads.
"""

from __future__ import annotations

import faulthandler
import os
import pickle
import signal
import sys
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


class ChildCrashed(RuntimeError):
    """The child doing the work died of a signal (a native library's crash), not of an exception."""


def fork_pays() -> bool:
    """A second core is there, and the platform is Linux (macOS's system libraries are not known
    to survive a fork; Windows has none)."""
    return sys.platform == "linux" and len(os.sched_getaffinity(0)) >= 2


def fork_child(work: Callable[[], None]) -> int | None:
    """Run ``work`` in a forked child and return its pid (exit code 0 when ``work`` returned, 1
    when it raised); None where a fork does not pay or fails, and nothing ran."""
    if not fork_pays():
        return None
    try:
        pid = os.fork()
    except OSError:
        return None
    if pid == 0:
        code = 1
        try:
            work()
            code = 0
        finally:
            os._exit(code)
    return pid


def child_succeeded(pid: int) -> bool:
    """Wait for the child ``pid``; whether its work returned."""
    return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) == 0


def contained(work: Callable[[], T]) -> T:
    """``work()`` in a forked child on Linux, so that a crash of native code (a segmentation fault)
    ends the child, not the process: its return value comes back pickled, an exception it raised is
    raised here (as ``RuntimeError`` with its type and message when it does not pickle), and a child
    killed by a signal raises :class:`ChildCrashed`. Elsewhere, or when the fork fails, ``work()``
    in this process."""
    if sys.platform != "linux":
        return work()
    read, write = os.pipe()
    try:
        pid = os.fork()
    except OSError:
        os.close(read)
        os.close(write)
        return work()
    if pid == 0:
        os.close(read)
        faulthandler.disable()  # a crash is the parent's to report, in one line
        code = 1
        try:
            try:
                payload = pickle.dumps((True, work()))
            except Exception as exc:  # noqa: BLE001 - handed to the parent, which raises it
                try:
                    payload = pickle.dumps((False, exc))
                except Exception:  # noqa: BLE001
                    payload = pickle.dumps((False, RuntimeError(f"{type(exc).__name__}: {exc}")))
            with os.fdopen(write, "wb") as pipe:
                pipe.write(payload)
            code = 0
        finally:
            os._exit(code)
    os.close(write)
    with os.fdopen(read, "rb") as pipe:
        data = pipe.read()
    status = os.waitpid(pid, 0)[1]
    if os.WIFSIGNALED(status):
        number = os.WTERMSIG(status)
        raise ChildCrashed(f"crashed with signal {number} ({signal.Signals(number).name})")
    if not data:
        raise ChildCrashed(f"exited with code {os.waitstatus_to_exitcode(status)} and no result")
    ok, value = pickle.loads(data)
    if ok:
        return value
    raise value
