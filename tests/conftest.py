"""The session's fuzzing: random property tests draw new cases on each run from one seed, printed
in the header (replay with ``AVCTL_FUZZ_SEED=N`` or ``--hypothesis-seed=N``; the seed takes
precedence over a test's ``derandomize``: measured, the slow fuzzing drew other cases on each of
four seeds); and the fuzz tests run under a memory cap, so that a runaway case (a
spline of 24 GB, once) fails as a MemoryError with its example instead of being killed."""

from __future__ import annotations

import os
import random
import resource

import pytest

FUZZ_MEMORY_CAP_BYTES = 8 * 2**30
"""The fuzz tests' data segment (heap and anonymous mappings) at most [bytes]: two workers' worth
fit the 24 GiB machines with room to spare."""


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    # The controller picks the seed; xdist's workers, started after, inherit it with the environment.
    seed = config.getoption("hypothesis_seed", None)
    if seed is None:
        seed = os.environ.get("AVCTL_FUZZ_SEED") or str(random.SystemRandom().randrange(2**32))
        config.option.hypothesis_seed = int(seed)
    os.environ["AVCTL_FUZZ_SEED"] = str(seed)


def pytest_report_header(config: pytest.Config) -> str:
    seed = config.getoption("hypothesis_seed")
    return f"fuzz seed: {seed} (replay the random cases: AVCTL_FUZZ_SEED={seed} or --hypothesis-seed={seed})"


@pytest.fixture(autouse=True)
def _fuzz_memory_cap(request: pytest.FixtureRequest):  # type: ignore[no-untyped-def]
    if "fuzz" not in request.node.module.__name__ or not hasattr(resource, "RLIMIT_DATA"):
        yield
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_DATA)
    cap = FUZZ_MEMORY_CAP_BYTES if hard == resource.RLIM_INFINITY else min(FUZZ_MEMORY_CAP_BYTES, hard)
    resource.setrlimit(resource.RLIMIT_DATA, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_DATA, (soft, hard))
