"""Plant speed: 60 s of driving (speed changes and a sine steer) at the 1 ms RK4 step.

Last line: JSON {"real_time_factor", "sim_time_s", "wall_s", "step_s", "compile_s"}.
Goal (issue: the simulated car): real_time_factor >= 200 on a 2-core machine, compile excluded.
"""

from __future__ import annotations

import json
import math
import time

from avctl.vehicle import Command, Environment, Plant, load_vehicle


def drive(plant: Plant, seconds: float) -> None:
    env = Environment(mu=0.95, wind_y_mps=-8.0)
    for k in range(round(seconds / 0.1)):
        t = k * 0.1
        phase = (t // 10) % 3  # accelerate, cruise, brake, in 10 s blocks
        throttle = (0.6, 0.15, 0.0)[int(phase)]
        brake = (0.0, 0.0, 0.6)[int(phase)]
        plant.advance(Command(throttle, brake, 0.04 * math.sin(0.8 * t)), env, 0.1)


def main() -> None:
    car = load_vehicle()
    t0 = time.perf_counter()
    warm = Plant(car)
    warm.reset(speed_mps=15.0)
    drive(warm, 0.2)
    compile_s = time.perf_counter() - t0
    plant = Plant(car)
    plant.reset(speed_mps=15.0)
    t0 = time.perf_counter()
    drive(plant, 60.0)
    wall = time.perf_counter() - t0
    print(
        json.dumps(
            {
                "real_time_factor": 60.0 / wall,
                "sim_time_s": 60.0,
                "wall_s": wall,
                "step_s": plant.settings.step_s,
                "compile_s": compile_s,
            }
        )
    )


if __name__ == "__main__":
    main()
