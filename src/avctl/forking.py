"""Work in a forked child beside the parent: where a second core pays for it, and a fork is safe;
or to contain a native library's crash.

Used for a first run's compilation (:mod:`avctl.sim.warmup`) and for drawing a run's figures
(:mod:`avctl.report.figures`): the child inherits everything imported and computed so far, and
leaves at once when done (no exit handlers, no flushing the parent's buffers). And for CommonRoad's
solution checker (:func:`contained`), which can die of a segmentation fault in its road-boundary
construction on a lanelet network that it otherwise reads; and for that checker's feasibility test
over the cores a run has (:class:`ForkedMap`): its steps are independent of each other.
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import pickle
import select
import signal
import sys
import time
from collections.abc import Callable, Sequence
from functools import partial
from typing import Generic, TypeVar

T = TypeVar("T")
X = TypeVar("X")


class ChildCrashed(RuntimeError):
    """The child doing the work died of a signal (a native library's crash), not of an exception."""


class ChildTimedOut(RuntimeError):
    """The child doing the work ran past its deadline, and was stopped (with its own children)."""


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


def contained(work: Callable[[], T], deadline: float | None = None) -> T:
    """``work()`` in a forked child on Linux, so that a crash of native code (a segmentation fault)
    ends the child, not the process: its return value comes back pickled, an exception it raised is
    raised here (as ``RuntimeError`` with its type and message when it does not pickle), and a child
    killed by a signal raises :class:`ChildCrashed`. With ``deadline`` (a ``time.monotonic()``
    time), a child still working then is killed, with the children it forked (its own process
    group), and :class:`ChildTimedOut` raised. Elsewhere, or when the fork fails, ``work()`` in
    this process (no deadline kept)."""
    if sys.platform != "linux":
        return work()
    try:
        pid, read = _forked(work, own_group=deadline is not None)
    except OSError:
        return work()
    if deadline is not None:
        try:
            ready, _, _ = select.select([read], [], [], max(deadline - time.monotonic(), 0.0))
        except BaseException:  # Ctrl-C while waiting: the child's group goes too
            _kill_group(pid, read)
            raise
        if not ready:
            _kill_group(pid, read)
            raise ChildTimedOut("ran past its time limit and was stopped")
    return _collect(pid, read)


def _kill_group(pid: int, read: int) -> None:
    """Kill the process group of child ``pid`` (itself and what it forked) and reap the child."""
    try:
        os.killpg(pid, signal.SIGKILL)
    except OSError:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    os.close(read)
    os.waitpid(pid, 0)


def cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


class ForkedMap(Generic[X, T]):
    """``work`` over ``items`` on ``processes`` forked children (Linux), started at once: child
    ``i`` takes items ``i, i + processes, ...`` (so that each gets early and late ones); this
    process is free meanwhile, :meth:`results` waits for them, in the order of ``items``. ``work``
    takes a list of items and returns one result each (it may stop early: missing results are None).
    In this process, at :meth:`results`, where a fork does not pay (one process, one item, not
    Linux) or fails. A child that raises or crashes raises at :meth:`results`, as :func:`contained`
    does; :meth:`cancel` ends the children instead."""

    def __init__(self, work: Callable[[list[X]], list[T]], items: Sequence[X], processes: int) -> None:
        self.work, self.items = work, list(items)
        n = min(processes, len(self.items)) if sys.platform == "linux" else 1
        self.shares = [list(range(i, len(self.items), max(n, 1))) for i in range(max(n, 1))]
        self.children: list[tuple[int, int] | None] = []
        for share in self.shares if n > 1 else []:
            try:
                self.children.append(_forked(partial(self._do, share)))
            except OSError:  # no more processes: this share here
                self.children.append(None)

    def _do(self, share: list[int]) -> list[T]:
        return self.work([self.items[k] for k in share])

    def results(self) -> list[T]:
        out: list[T | None] = [None] * len(self.items)
        children = self.children or [None] * len(self.shares)
        for share, child in zip(self.shares, children, strict=True):
            values = _collect(*child) if child is not None else self._do(share)
            for k, value in zip(share, _padded(values, len(share)), strict=True):
                out[k] = value
        self.children = []
        return out  # type: ignore[return-value]

    def cancel(self) -> None:
        """End the children still running (their results are not wanted)."""
        for child in self.children:
            if child is not None:
                with contextlib.suppress(OSError):
                    os.kill(child[0], signal.SIGKILL)
                os.close(child[1])
                os.waitpid(child[0], 0)
        self.children = []


def _padded(values: list[T], n: int) -> list[T]:
    return [*values, *([None] * (n - len(values)))]  # type: ignore[list-item]


def _forked(work: Callable[[], T], own_group: bool = False) -> tuple[int, int]:
    """Fork a child that pickles ``work()`` (or the exception it raised) into a pipe: (pid, read
    end); with ``own_group``, the child leads a process group of its own (so that it can be killed
    with what it forks)."""
    read, write = os.pipe()
    try:
        pid = os.fork()
    except OSError:
        os.close(read)
        os.close(write)
        raise
    if pid == 0:
        os.close(read)
        if own_group:
            os.setpgid(0, 0)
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
    if own_group:  # here too, so that the group exists whichever of the two runs first
        with contextlib.suppress(OSError):
            os.setpgid(pid, pid)
    return pid, read


def _collect(pid: int, read: int):  # type: ignore[no-untyped-def]
    """The result of a child of :func:`_forked`: its value, its exception raised, or ChildCrashed."""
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
