"""JSBSim flights: every Table 1 flight flies its smoke duration, LTO flights reach the
ground's vicinity and climb away, turbulence is felt, divergence is reported."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from conftest import run_pipeline_script

from aerofdc.config import compose, validate
from aerofdc.data import signals
from aerofdc.sim.simulate import FlightDiverged, control_pilot, fly

FT = 0.3048


def test_every_flight_of_table_1_flies_its_smoke_duration(smoke_run):
    cfg = validate(compose("smoke"))
    summary = pd.read_csv(smoke_run / "data" / "flights" / "flights.csv")
    assert sorted(summary.flight) == sorted(cfg.flights)
    for row in summary.itertuples():
        flight = cfg.flights[row.flight]
        table = pd.read_parquet(smoke_run / "data" / "flights" / f"{row.flight}.parquet")
        assert table.time_s.iloc[-1] == pytest.approx(flight.duration_min * 60)
        rate = 1 / np.median(np.diff(table.time_s))
        assert rate == pytest.approx(cfg.aircraft[flight.aircraft].recorder_hz)
        assert np.isfinite(table.to_numpy()).all()
        assert (smoke_run / "reports" / "flights" / f"{row.flight}.png").stat().st_size > 10_000


def test_conventions_hold_in_level_flight(smoke_run):
    table = pd.read_parquet(smoke_run / "data" / "flights" / "B1_cruise.parquet")
    assert table.true_Gz_g.median() == pytest.approx(-1.0, abs=0.05)  # specific force, z down
    # NED from the start: z is minus the height gained
    climb = table.h_agl_m - table.h_agl_m.iloc[0]
    assert np.allclose(table.true_z_m, -climb, atol=1.0)
    assert table.true_x_m.iloc[0] == 0 and table.true_y_m.iloc[0] == 0
    assert table.psi_deg.between(0, 360).all()


@pytest.mark.parametrize("name", ["Y_lto", "B2_lto"])
def test_lto_flights_go_below_100_ft_and_climb_away(smoke_run, name):
    table = pd.read_parquet(smoke_run / "data" / "flights" / f"{name}.parquet")
    h = table.h_agl_m.to_numpy()
    lowest = int(np.argmin(h))
    assert h[lowest] < 100 * FT
    assert h[lowest:].max() > h[lowest] + 100, "no go-around after the approach"


def _fly_short(name: str, severity: int, seconds: float = 90.0):
    cfg = validate(
        compose(
            "smoke",
            [
                f"flights.{name}.turbulence.severity={severity}",
                f"flights.{name}.duration_min={seconds / 60}",
            ],
        )
    )
    f = cfg.flights[name]
    return fly(name, f, cfg.aircraft[f.aircraft], cfg.simulate, seed=3).table


def test_turbulence_raises_alpha_and_beta_variance():
    calm, rough = _fly_short("D_cruise", 0), _fly_short("D_cruise", 4)
    for column in ("true_alpha_deg", "true_beta_deg"):
        # sample-to-sample changes: the gusts, not the slow manoeuvres
        assert np.diff(rough[column]).std() > 2 * np.diff(calm[column]).std(), column


def test_a_diverging_flight_raises_a_message_naming_it():
    cfg = validate(compose("smoke", ["simulate.envelope.alpha_max_deg=0.5"]))
    f = cfg.flights["B1_cruise"]
    with pytest.raises(FlightDiverged, match=r"^flight B1_cruise stalled: alpha .* at t=.* s$"):
        fly("B1_cruise", f, cfg.aircraft["B1"], cfg.simulate, seed=0)


def test_simulate_stage_fails_on_divergence_and_writes_nothing(tmp_path):
    done = run_pipeline_script(
        "simulate", "simulate.envelope.bank_max_deg=0.01", "simulate.workers=1", cwd=tmp_path
    )
    assert done.returncode != 0
    assert "flight Y_lto left its envelope: bank" in done.stderr
    assert not (tmp_path / "data" / "flights").exists()
    assert not any((tmp_path / "data").glob(".*tmp")) if (tmp_path / "data").exists() else True


def test_measurement_noise_follows_table_2(smoke_run):
    table = pd.read_parquet(smoke_run / "data" / "flights" / "Y_lto.parquet")
    for s in signals.SIGNALS:
        error = table[s.column] - table[signals.true_column(s.column)]
        if s.name == "psi":
            error = (error + 180) % 360 - 180
        assert error.std() == pytest.approx(s.noise_std, rel=0.1), s.name


def test_stick_noise_keeps_its_time_constant_at_the_control_rate():
    cfg = validate(compose("smoke"))
    name = next(n for n, f in cfg.flights.items() if f.stick_noise > 0)
    flight, sim = cfg.flights[name], cfg.simulate
    pilot = control_pilot(flight, cfg.aircraft[flight.aircraft], sim, np.random.default_rng(0), 0.0)
    x = np.array([pilot.noise()[0] for _ in range(20_000)])
    lag = round(flight.stick_noise_tau_s * sim.control_hz)  # one time constant, in pilot steps
    autocorrelation = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert autocorrelation == pytest.approx(np.exp(-1), abs=0.05)
