"""Benchmark of the data stages on this machine (run: `make bench`).

Prints, per aircraft, simulated seconds per wall-clock second of JSBSim with its pilot
(median of 3 flights of 120 s, one process), and SDIs per second of the stack stage's
`stack_flight` on a simulated, fault-injected 20 min flight at the paper's 0.54 s stride
(median of 5). Numbers are for one core; the simulate stage runs flights in parallel.
"""

from __future__ import annotations

import statistics
import time

from aerofdc.config import as_dict, compose, validate
from aerofdc.data.faults import inject, plan_faults
from aerofdc.data.sdi import stack_flight
from aerofdc.sim.simulate import flight_seed, fly

FLIGHT_OF = {"Y": "Y_lto", "B1": "B1_cruise", "B2": "B2_lto", "D": "D_cruise"}


def main() -> None:
    cfg = validate(compose("smoke"))
    print("simulate (JSBSim 120 Hz, pilot 30 Hz, 1 process): simulated s per wall s, median of 3")
    for aircraft, name in FLIGHT_OF.items():
        f = cfg.flights[name]
        flight = {**as_dict(f), "duration_min": 2.0}
        rates = []
        for seed in range(3):
            r = fly(name, flight, as_dict(cfg.aircraft[aircraft]), as_dict(cfg.simulate), seed)
            rates.append(r.sim_s / r.wall_s)
        model = cfg.aircraft[aircraft].model
        print(f"  {aircraft:3s} {model:5s} {name:10s} {statistics.median(rates):7.0f} sim-s/s")

    f = cfg.flights["D_cruise"]
    table = fly(
        "D_cruise",
        {**as_dict(f), "duration_min": 20.0},
        as_dict(cfg.aircraft["D"]),
        as_dict(cfg.simulate),
        0,
    ).table
    rng = flight_seed(1, "D_cruise")
    plan = plan_faults(float(table.time_s.iloc[-1]), 60.0, 10.0, rng)
    faulty = inject(table, plan, rng)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        sdi, _, _ = stack_flight(
            faulty,
            plan,
            aircraft="D",
            flight="D_cruise",
            window_s=30.0,
            stride_s=0.54,
            min_fault_s=2.0,
            segment_s=300.0,
        )
        times.append(time.perf_counter() - t0)
    print(
        f"stack (20 min at 20 Hz, stride 0.54 s): {len(sdi)} SDIs, "
        f"{len(sdi) / statistics.median(times):,.0f} SDIs/s (median of 5)"
    )


if __name__ == "__main__":
    main()
