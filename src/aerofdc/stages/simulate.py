"""DVC stage `simulate`: fly the flights of Table 1 in JSBSim (see aerofdc.sim.simulate).

Writes data/flights/<flight>.parquet (time_s, measured and true_ signals, h_agl_m),
data/flights/flights.csv (one row per flight) and a trace figure per flight under
reports/flights/. A diverged flight is reported and written nowhere; the stage then fails.
"""

import logging

import pandas as pd

from aerofdc.artifacts import Artifacts
from aerofdc.config import Config
from aerofdc.io import atomic_dir, write_table
from aerofdc.report.flight_figures import plot_flight_trace
from aerofdc.sim.simulate import FlightDiverged, check_flights, fly_all

log = logging.getLogger(__name__)


def run(cfg: Config) -> None:
    check_flights(cfg)
    rows, failures = [], []
    with (
        atomic_dir(Artifacts.of(cfg).flights) as out,
        atomic_dir(Artifacts.of(cfg).flight_figures) as figs,
    ):
        for result in fly_all(cfg):
            if isinstance(result, FlightDiverged):
                failures.append(str(result))
                log.error("%s", result)
                continue
            flight = cfg.flights[result.name]
            write_table(result.table, out / f"{result.name}.parquet")
            plot_flight_trace(
                result.table,
                f"{result.name}: {flight.aircraft} ({cfg.aircraft[flight.aircraft].model}), "
                f"{flight.condition}",
                figs / f"{result.name}.png",
            )
            speed = result.sim_s / result.wall_s
            log.info(
                f"{result.name}: {result.sim_s:.0f} sim-s in {result.wall_s:.1f} s "
                f"({speed:.0f} sim-s per wall-s), mass {result.mass_kg / 1000:.1f} t"
            )
            rows.append(
                {
                    "flight": result.name,
                    "aircraft": flight.aircraft,
                    "model": cfg.aircraft[flight.aircraft].model,
                    "condition": flight.condition,
                    "duration_s": float(result.table.time_s.iloc[-1]),
                    "recorder_hz": cfg.aircraft[flight.aircraft].recorder_hz,
                    "mass_kg": round(result.mass_kg),
                    "sim_s_per_wall_s": round(speed),
                }
            )
        if failures:
            raise SystemExit(f"simulate: {len(failures)} flight(s) diverged; nothing was written")
        summary = pd.DataFrame(rows).sort_values("flight").drop(columns="sim_s_per_wall_s")
        summary.to_csv(out / "flights.csv", index=False)
    log.info("\n%s", pd.DataFrame(rows).sort_values("flight").to_string(index=False))
