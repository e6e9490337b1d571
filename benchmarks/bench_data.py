"""Benchmark of the data stages on this machine (run: `make bench`).

Prints, per aircraft, simulated seconds per wall-clock second of JSBSim with its pilot
(median of 3 flights of 120 s, one process), and SDIs per second of the stack stage's
`stack_flight` on a simulated, fault-injected 20 min flight at the paper's 0.54 s stride
(median of 5). Numbers are for one core; the simulate stage runs flights in parallel.
`--quick`: the same lines at the smallest size (one 30 s flight per aircraft, stack once on a
2 min flight), to check that the benchmark runs; its numbers are noisier.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

from aerofdc.config import compose, validate
from aerofdc.data.faults import inject, plan_faults
from aerofdc.data.sdi import stack_flight
from aerofdc.sim.simulate import flight_seed, fly

FLIGHT_OF = {"Y": "Y_lto", "B1": "B1_cruise", "B2": "B2_lto", "D": "D_cruise"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the smallest size (a check)")
    args = parser.parse_args()
    flight_min, flights, stack_min, stacks = (0.5, 1, 2.0, 1) if args.quick else (2.0, 3, 20.0, 5)
    cfg = validate(compose("smoke"))
    print(
        "simulate (JSBSim 120 Hz, pilot 30 Hz, 1 process): simulated s per wall s, "
        f"median of {flights}"
    )
    for aircraft, name in FLIGHT_OF.items():
        flight = dataclasses.replace(cfg.flights[name], duration_min=flight_min)
        rates = []
        for seed in range(flights):
            r = fly(name, flight, cfg.aircraft[aircraft], cfg.simulate, seed)
            rates.append(r.sim_s / r.wall_s)
        model = cfg.aircraft[aircraft].model
        print(f"  {aircraft:3s} {model:5s} {name:10s} {statistics.median(rates):7.0f} sim-s/s")

    table = fly(
        "D_cruise",
        dataclasses.replace(cfg.flights["D_cruise"], duration_min=stack_min),
        cfg.aircraft["D"],
        cfg.simulate,
        0,
    ).table
    rng = flight_seed(1, "D_cruise")
    plan = plan_faults(float(table.time_s.iloc[-1]), 60.0, 10.0, rng)
    faulty = inject(table, plan, rng)
    times = []
    for _ in range(stacks):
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
        f"stack ({stack_min:g} min at 20 Hz, stride 0.54 s): {len(sdi)} SDIs, "
        f"{len(sdi) / statistics.median(times):,.0f} SDIs/s (median of {stacks})"
    )


if __name__ == "__main__":
    main()
