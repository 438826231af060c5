"""Startup: ``avctl run paper-lane-change`` with figures, the first time (an empty numba cache: every
kernel compiles) and again (warm: the kernels load from the cache), each a fresh process.

Goals (issue 19): cold <= 8 s, warm <= 2.0 s. Last line: JSON {"cold_s", "warm_s", "warm_runs"}.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def timed_run(out: Path, cache: Path) -> float:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    avctl = [sys.executable, "-m", "avctl.cli", "run", "paper-lane-change", "--out", str(out)]
    t0 = time.perf_counter()
    subprocess.run(avctl, env=env, check=True, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="avctl-startup-") as tmp:
        cache = Path(tmp) / "numba-cache"
        cold = timed_run(Path(tmp) / "cold", cache)
        warm = [timed_run(Path(tmp) / f"warm{i}", cache) for i in range(3)]
        shutil.rmtree(cache)
    print(json.dumps({"cold_s": cold, "warm_s": min(warm), "warm_runs": warm}))


if __name__ == "__main__":
    main()
