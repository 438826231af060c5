"""Work in a forked child beside the parent: where a second core pays for it, and a fork is safe.

Used for a first run's compilation (:mod:`avctl.sim.warmup`) and for drawing a run's figures
(:mod:`avctl.report.figures`): the child inherits everything imported and computed so far, and
leaves at once when done (no exit handlers, no flushing the parent's buffers).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable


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
