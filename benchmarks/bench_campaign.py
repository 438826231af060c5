"""Campaign throughput: 40 runs of the paper's lane change (random mu, mass, wind, stiffness guess)
on 1 and 2 local workers, and on a Dask LocalCluster with 2 workers.

Last line: JSON {"speedup_2_workers", "dask_matches_local", "wall_1_worker_s", "wall_2_workers_s",
"wall_dask_s", "runs"}. Goal: speedup_2_workers >= 1.6.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import pandas as pd

from avctl.campaign.runner import comparable, run_campaign
from avctl.campaign.spec import load_campaign

SPEC = """
[campaign]
name = "bench"
scenario = "paper-lane-change"
controller = "e-mpc"
samples = 40
seed = 11
[random]
"scenario.mu" = { uniform = [0.5, 1.0] }
"vehicle.mass_kg" = { uniform = [1260.0, 1890.0] }
"scenario.wind_scale" = { uniform = [0.0, 2.0] }
"rls.initial_scale" = { uniform = [0.5, 1.5] }
"""


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "spec.toml"
        f.write_text(SPEC)
        spec = load_campaign(f)
        warm = Path(tmp) / "warm.toml"  # start the forkserver and load the compiled caches once
        warm.write_text(SPEC.replace("samples = 40", "samples = 2"))
        run_campaign(load_campaign(warm), Path(tmp) / "warm", workers=2, progress=False)
        walls, frames = {}, {}
        for workers in (1, 2):
            t0 = time.perf_counter()
            frames[workers] = run_campaign(spec, Path(tmp) / f"w{workers}", workers=workers, progress=False)
            walls[workers] = time.perf_counter() - t0
        import distributed

        with (
            distributed.LocalCluster(
                n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
            ) as cluster,
            distributed.Client(cluster) as client,
        ):
            t0 = time.perf_counter()
            dask_df = run_campaign(spec, Path(tmp) / "dask", scheduler=client, progress=False)
            wall_dask = time.perf_counter() - t0
        try:
            pd.testing.assert_frame_equal(comparable(dask_df), comparable(frames[1]))
            matches = True
        except AssertionError:
            matches = False
    print(
        json.dumps(
            {
                "speedup_2_workers": walls[1] / walls[2],
                "dask_matches_local": matches,
                "wall_1_worker_s": walls[1],
                "wall_2_workers_s": walls[2],
                "wall_dask_s": wall_dask,
                "runs": spec.n_runs,
                "ok_runs": int((frames[1].status == "ok").sum()),
            }
        )
    )


if __name__ == "__main__":
    main()
