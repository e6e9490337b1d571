"""Every configured flight flown again under another simulation seed, for flights no model
trained or chose anything on (the generalize stage): `fresh_flights` with Table 3's faults
injected by the same seed, `clean_flights` with none, for false alarms per fault-free hour.
Each is flown for `generalize.flight_scale` of its duration; a flight that diverges is logged
and left out."""

from __future__ import annotations

import dataclasses
import logging
from typing import NamedTuple

import pandas as pd

from aerofdc.config import Config
from aerofdc.data import signals
from aerofdc.data.faults import NO_FAULTS
from aerofdc.sim.simulate import FlightDiverged, fly_all, inject_seeded

log = logging.getLogger(__name__)


class Flown(NamedTuple):
    """A flight flown again: its measured signals (`table`), and its fault plan (empty when
    no fault was injected)."""

    name: str
    aircraft: str
    table: pd.DataFrame  # time_s and the measured columns
    plan: pd.DataFrame


def _fly_again(cfg: Config, seed: int, what: str) -> list[Flown]:
    """Every configured flight flown with simulation seed `seed`, sorted by flight, no fault."""
    scale = cfg.generalize.flight_scale
    flights = {
        name: dataclasses.replace(f, duration_min=f.duration_min * scale)
        for name, f in cfg.flights.items()
    }
    again = dataclasses.replace(
        cfg, simulate=dataclasses.replace(cfg.simulate, seed=seed), flights=flights
    )
    out = []
    for result in fly_all(again):
        if isinstance(result, FlightDiverged):
            log.warning("%s flight left out: %s", what, result)
            continue
        clean = result.table[[signals.TIME_COLUMN, *signals.COLUMNS]]
        out.append(Flown(result.name, cfg.flights[result.name].aircraft, clean, NO_FAULTS))
    return sorted(out, key=lambda flown: flown.name)


def fresh_flights(cfg: Config) -> list[Flown]:
    """Every configured flight flown and injected again with `generalize.fresh_seed`."""
    seed = cfg.generalize.fresh_seed
    out = []
    for flown in _fly_again(cfg, seed, "fresh"):
        faulty, plan = inject_seeded(flown.table, cfg.inject, seed, flown.name)
        out.append(flown._replace(table=faulty, plan=plan))
    return out


def clean_flights(cfg: Config) -> list[Flown]:
    """Every configured flight flown once more with `generalize.clean_seed`, no fault."""
    return _fly_again(cfg, cfg.generalize.clean_seed, "fault-free")
