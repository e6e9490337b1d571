"""Fly one flight of Table 1 in JSBSim and record true and measured signals.

A flight is an aircraft config (JSBSim model, mass, recorder rate, envelope) plus a flight
config (pilot, altitude, speed, turbulence, duration). The flight is checked as it flies:
a NaN, a crash, a stall or leaving the envelope raises `FlightDiverged` naming the flight,
the time and the cause, and nothing of that flight is returned.
"""

from __future__ import annotations

import math
import multiprocessing
import sys
import time
import zlib
from collections.abc import Iterator
from dataclasses import asdict, dataclass, fields
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from tqdm import tqdm

from aerofdc.config import Aircraft, Config, Flight, Inject, Simulate, check
from aerofdc.data import signals
from aerofdc.data.faults import plan_and_inject
from aerofdc.sim import jsbsim_models
from aerofdc.sim.pilots import PILOTS, Gains, Pilot, State

if TYPE_CHECKING:  # for the annotations only: fly imports jsbsim where it runs
    import jsbsim

FT, KT, LB = 0.3048, 0.514444, 0.45359237
SIM_HZ = 120  # JSBSim's default integration rate
EARTH_A, EARTH_E2 = 6378137.0, 6.69437999014e-3  # WGS-84


class FlightDiverged(RuntimeError):
    """A flight left its envelope; the message names flight, time and cause."""

    trace: list[tuple[float, ...]]  # set by `fly`: the rows recorded so far


@dataclass
class FlightResult:
    name: str
    table: pd.DataFrame  # time_s, measured columns, true_ columns, h_agl_m
    sim_s: float
    wall_s: float
    mass_kg: float


def flight_seed(seed: int, name: str) -> np.random.Generator:
    """One generator per flight, independent of the order or process flights run in."""
    return np.random.default_rng([seed, zlib.crc32(name.encode())])


def inject_seeded(
    clean: pd.DataFrame, inject: Inject, seed: int, name: str
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Table 3's faults on flight `name` flown with simulation seed `seed` (the fresh flights of
    `make generalize`, `aerofdc simulate-log`): drawn from (seed, "<name>:faults"), so one seed
    repeats a flight and its faults together. Returns (faulty table, fault plan)."""
    return plan_and_inject(
        clean, inject.block_s, inject.min_duration_s, flight_seed(seed, f"{name}:faults")
    )


def _ned_scale(lat0: float) -> tuple[float, float]:
    """Metres per radian of latitude and of longitude at geodetic latitude lat0 (rad)."""
    s2 = math.sin(lat0) ** 2
    meridian = EARTH_A * (1 - EARTH_E2) / (1 - EARTH_E2 * s2) ** 1.5
    normal = EARTH_A / math.sqrt(1 - EARTH_E2 * s2)
    return meridian, normal * math.cos(lat0)


def _set_mass(fdm: jsbsim.FGFDMExec, target_kg: float) -> float:
    """Scale the fuel load towards the paper's mass; the model's empty weight is a floor."""
    tanks = [
        line.split()[0]
        for line in fdm.query_property_catalog("contents-lbs").splitlines()
        if line.startswith("propulsion/tank")
    ]
    fuel = sum(fdm[t] for t in tanks)
    dry = fdm["inertia/weight-lbs"] - fuel
    if fuel <= 0:
        return dry * LB
    # Between 10 % of the default fuel (never dry tanks) and full tanks.
    full = min(100.0 / fdm[t.replace("contents-lbs", "pct-full")] for t in tanks if fdm[t] > 0)
    scale = min(max((target_kg / LB - dry) / fuel, 0.1), full)
    for t in tanks:
        fdm[t] = fdm[t] * scale
    return (dry + fuel * scale) * LB


def _state(fdm: jsbsim.FGFDMExec, t: float) -> State:
    return State(
        t=t,
        h_agl=fdm["position/h-agl-ft"] * FT,
        vs=fdm["velocities/h-dot-fps"] * FT,
        V=fdm["velocities/vt-fps"] * FT,
        alpha=fdm["aero/alpha-deg"],
        beta=fdm["aero/beta-deg"],
        theta=fdm["attitude/theta-deg"],
        phi=fdm["attitude/phi-deg"],
        psi=fdm["attitude/psi-deg"],
        p=math.degrees(fdm["velocities/p-rad_sec"]),
        q=math.degrees(fdm["velocities/q-rad_sec"]),
        r=math.degrees(fdm["velocities/r-rad_sec"]),
    )


def _check(name: str, s: State, env: dict) -> None:
    values = [getattr(s, f.name) for f in fields(s)]
    if not all(math.isfinite(v) for v in values):
        raise FlightDiverged(f"flight {name}: NaN in the simulated state at t={s.t:.1f} s")
    problems = (
        (s.h_agl < env["min_agl_m"], f"crashed: {s.h_agl:.1f} m above ground"),
        (
            s.alpha > env["alpha_max_deg"],
            f"stalled: alpha {s.alpha:.1f} deg > {env['alpha_max_deg']}",
        ),
        (abs(s.phi) > env["bank_max_deg"], f"left its envelope: bank {s.phi:.1f} deg"),
        (abs(s.theta) > env["pitch_max_deg"], f"left its envelope: pitch {s.theta:.1f} deg"),
        (s.V < env["speed_min_mps"], f"left its envelope: airspeed {s.V:.1f} m/s"),
    )
    for bad, what in problems:
        if bad:
            raise FlightDiverged(f"flight {name} {what} at t={s.t:.1f} s")


def control_pilot(
    flight: Flight, aircraft: Aircraft, sim: Simulate, rng: np.random.Generator, psi0: float
) -> Pilot:
    """The flight's pilot at `sim.control_hz`: its loops and its stick noise share that step
    (at JSBSim's 120 Hz instead, the noise's time constant would be 4x the configured one)."""
    return PILOTS[flight.pilot](flight, Gains(**aircraft.gains), rng, 1.0 / sim.control_hz, psi0)


def fly(
    name: str,
    flight: Flight,
    aircraft: Aircraft,
    sim: Simulate,
    seed: int,
    workdir: str | None = None,
) -> FlightResult:
    """Fly `flight` with `aircraft`; returns the recorded table or raises FlightDiverged."""
    import jsbsim

    rng = flight_seed(seed, name)
    root = jsbsim_models.build_root(aircraft.model, tuple(aircraft.patches), workdir)
    jsbsim.FGJSBBase().debug_lvl = 0
    fdm = jsbsim.FGFDMExec(str(root))
    fdm.set_debug_level(0)
    fdm.load_model(aircraft.model)
    fdm.disable_output()
    dt = 1.0 / SIM_HZ
    fdm.set_dt(dt)

    altitude = float(flight.altitude_m)
    start_agl = float(flight.start_agl_m if flight.start_agl_m is not None else altitude)
    psi0 = float(rng.uniform(0, 360))
    fdm["ic/h-sl-ft"] = start_agl / FT
    fdm["ic/terrain-elevation-ft"] = 0.0
    fdm["ic/vt-kts"] = float(flight.speed_mps) / KT
    fdm["ic/psi-true-deg"] = psi0
    fdm["ic/gamma-deg"] = float(flight.start_gamma_deg)
    fdm["ic/alpha-deg"] = float(aircraft.alpha0_deg)
    fdm["ic/lat-geod-deg"] = float(flight.lat_deg)
    fdm["ic/long-gc-deg"] = float(flight.lon_deg)
    turbulence = flight.turbulence
    if turbulence.severity > 0:
        # JSBSim's MIL-HDBK-1797 Dryden model, seeded for reproducibility.
        fdm["atmosphere/randomseed"] = int(rng.integers(1, 2**31 - 1))
        fdm["atmosphere/turb-type"] = 3
        fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = (
            turbulence.wind_20ft_mps / FT
        )
        fdm["atmosphere/turbulence/milspec/severity"] = turbulence.severity
    mass_kg = _set_mass(fdm, float(aircraft.mass_kg))
    if not fdm.run_ic():
        raise FlightDiverged(f"flight {name}: JSBSim could not initialise {aircraft.model}")
    fdm["propulsion/set-running"] = -1
    # Constant mass: the paper gives one mass per aircraft, and long flights must not run dry.
    fdm["propulsion/fuel_freeze"] = 1
    fdm["gear/gear-cmd-norm"] = 0.0
    fdm["gear/gear-pos-norm"] = 0.0
    n_engines = fdm.get_propulsion().get_num_engines()

    pilot = control_pilot(flight, aircraft, sim, rng, psi0)
    control_every = SIM_HZ // sim.control_hz
    record_every = SIM_HZ // aircraft.recorder_hz
    settle_s = float(sim.settle_s)
    duration_s = float(flight.duration_min) * 60.0
    n_steps = round((settle_s + duration_s) * SIM_HZ)
    env = {**asdict(sim.envelope), **aircraft.envelope}  # the aircraft's own limits first

    rows: list[tuple[float, ...]] = []
    origin = None
    wall0 = time.perf_counter()
    for step in range(n_steps + 1):
        t = step * dt
        if step % control_every == 0:
            s = _state(fdm, t)
            try:
                _check(name, s, env)
            except FlightDiverged as diverged:
                diverged.trace = rows  # recorded so far, for a diagnostic plot
                raise
            c = pilot(s)
            fdm["fcs/elevator-cmd-norm"] = c.elevator
            fdm["fcs/aileron-cmd-norm"] = c.aileron
            fdm["fcs/rudder-cmd-norm"] = c.rudder
            for k in range(n_engines):
                fdm[f"fcs/throttle-cmd-norm[{k}]"] = c.throttle
        if t >= settle_s and step % record_every == 0:
            lat, lon, h = (
                fdm["position/lat-geod-rad"],
                fdm["position/long-gc-rad"],
                fdm["position/h-sl-ft"] * FT,
            )
            if origin is None:
                origin = (lat, lon, h, *_ned_scale(lat))
            lat0, lon0, h0, m_lat, m_lon = origin
            rows.append(
                (
                    t - settle_s,
                    fdm["velocities/vt-fps"] * FT,
                    fdm["aero/alpha-deg"],
                    fdm["aero/beta-deg"],
                    math.degrees(fdm["velocities/p-rad_sec"]),
                    math.degrees(fdm["velocities/q-rad_sec"]),
                    math.degrees(fdm["velocities/r-rad_sec"]),
                    fdm["attitude/psi-deg"],
                    fdm["attitude/theta-deg"],
                    fdm["attitude/phi-deg"],
                    fdm["accelerations/n-pilot-x-norm"],
                    fdm["accelerations/n-pilot-y-norm"],
                    fdm["accelerations/n-pilot-z-norm"],
                    (lat - lat0) * m_lat,
                    (lon - lon0) * m_lon,
                    -(h - h0),
                    fdm["position/h-agl-ft"] * FT,
                )
            )
        if step < n_steps and not fdm.run():
            raise FlightDiverged(f"flight {name}: JSBSim stopped at t={t:.1f} s")
    wall_s = time.perf_counter() - wall0

    true = np.asarray(rows, dtype=np.float64)
    table = pd.DataFrame({signals.TIME_COLUMN: true[:, 0]})
    measured = measure(true[:, 1:16], rng)
    for i, column in enumerate(signals.COLUMNS):
        table[column] = measured[:, i]
    for i, column in enumerate(signals.COLUMNS):
        table[signals.true_column(column)] = true[:, 1 + i]
    table["h_agl_m"] = true[:, 16]
    return FlightResult(name, table, sim_s=n_steps * dt, wall_s=wall_s, mass_kg=mass_kg)


def measure(true: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Add Table 2's Gaussian measurement noise to true signals [T, 15]."""
    std = np.array([s.noise_std for s in signals.SIGNALS])
    measured = true + rng.standard_normal(true.shape) * std
    measured[:, signals.HEADING_ROW] %= 360.0  # a heading sensor reads in [0, 360)
    return measured


def _fly_task(
    task: tuple[str, Flight, Aircraft, Simulate, int],
) -> tuple[str, FlightResult | FlightDiverged]:
    name, flight, aircraft, sim, seed = task
    try:
        return name, fly(name, flight, aircraft, sim, seed)
    except FlightDiverged as diverged:
        return name, FlightDiverged(str(diverged))  # without the trace: keep the pickle small


def fly_all(cfg: Config) -> Iterator[FlightResult | FlightDiverged]:
    """Fly every configured flight in `cfg.simulate.workers` processes, with a progress bar.
    Yields results as flights finish; a diverged flight yields its FlightDiverged."""
    tasks = [
        (name, f, cfg.aircraft[f.aircraft], cfg.simulate, cfg.simulate.seed)
        for name, f in cfg.flights.items()
    ]
    total_s = sum(f.duration_min * 60 for f in cfg.flights.values())
    workers = min(cfg.simulate.workers, len(tasks))
    with tqdm(total=round(total_s), unit="sim-s", desc="simulate", file=sys.stderr) as bar:
        results: Iterator[tuple[str, FlightResult | FlightDiverged]]
        if workers == 1:
            results = map(_fly_task, tasks)
            pool = None
        else:
            pool = multiprocessing.get_context("spawn").Pool(workers)
            results = pool.imap_unordered(_fly_task, tasks)
        try:
            for name, result in results:
                bar.update(round(cfg.flights[name].duration_min * 60))
                yield result
        finally:
            if pool is not None:
                pool.terminate()


def check_flights(cfg: Config) -> None:
    """What only JSBSim and the pilots know of `aircraft`, `flights` and `simulate`: installed
    models, patches, gain names and rates that divide JSBSim's step; ConfigError naming the key."""
    gain_names = {f.name for f in fields(Gains)}
    for name, a in cfg.aircraft.items():
        k = f"aircraft.{name}"
        check(
            (jsbsim_models.installed_root() / "aircraft" / a.model / f"{a.model}.xml").is_file(),
            f"{k}.model",
            f"no JSBSim model {a.model!r} in the installed jsbsim package",
        )
        for p in a.patches:
            check(
                p in jsbsim_models.PATCHES,
                f"{k}.patches",
                f"unknown patch {p!r}; known: {', '.join(jsbsim_models.PATCHES)}",
            )
        check(
            0 < a.recorder_hz <= SIM_HZ and SIM_HZ % a.recorder_hz == 0,
            f"{k}.recorder_hz",
            f"must divide JSBSim's {SIM_HZ} Hz, got {a.recorder_hz}",
        )
        for g in a.gains:
            check(
                g in gain_names,
                f"{k}.gains.{g}",
                f"unknown gain; known: {', '.join(sorted(gain_names))}",
            )
    hz = cfg.simulate.control_hz
    check(
        0 < hz <= SIM_HZ and SIM_HZ % hz == 0,
        "simulate.control_hz",
        f"must divide JSBSim's {SIM_HZ} Hz, got {hz}",
    )
    for name, f in cfg.flights.items():
        check(
            f.pilot in PILOTS,
            f"flights.{name}.pilot",
            f"unknown pilot {f.pilot!r}; known: {', '.join(PILOTS)}",
        )
