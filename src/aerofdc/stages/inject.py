"""DVC stage `inject`: add Table 3's sensor faults to every simulated flight (aerofdc.data.faults).

Writes data/injected/<flight>.parquet (time_s, measured signals with faults, per-sample
`case` and `fault_id`), data/injected/faults.parquet (one row per fault: flight, case,
start_s, end_s, magnitudes), data/injected/flights.csv, and reports/injection.png.
"""

import logging

import pandas as pd

from aerofdc.artifacts import Artifacts
from aerofdc.config import Config
from aerofdc.data import signals
from aerofdc.data.faults import plan_and_inject
from aerofdc.io import atomic_dir, write_table
from aerofdc.report.flight_figures import plot_injection
from aerofdc.sim.simulate import flight_seed

log = logging.getLogger(__name__)


def run(cfg: Config) -> None:
    art = Artifacts.of(cfg)
    source = art.flights
    summary_path = source / "flights.csv"
    art.require(summary_path, "simulate")
    flights = pd.read_csv(summary_path)
    plans = []
    with atomic_dir(art.injected) as out:
        for row in flights.itertuples():
            clean = pd.read_parquet(
                source / f"{row.flight}.parquet", columns=[signals.TIME_COLUMN, *signals.COLUMNS]
            )
            rng = flight_seed(cfg.inject.seed, row.flight)
            faulty, plan = plan_and_inject(
                clean, cfg.inject.block_s, cfg.inject.min_duration_s, rng
            )
            write_table(faulty, out / f"{row.flight}.parquet")
            plans.append(plan.assign(flight=row.flight, aircraft=row.aircraft))
            if row.Index == 0:
                plot_injection(clean, faulty, plan, art.report("inject", "figure"))
            log.info(
                f"{row.flight}: {len(plan)} faults, cases "
                f"{plan.case.value_counts().sort_index().to_dict()}"
            )
        write_table(pd.concat(plans, ignore_index=True), out / "faults.parquet")
        flights.to_csv(out / "flights.csv", index=False)
