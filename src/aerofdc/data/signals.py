"""The 15 sensor signals of the SDI: names, units, sign conventions and Table 2 noise.

This module is the only place that lists them. Every stage, the flight-log reader and the
figures take names, order, units and noise from here.

Conventions (fixed for the whole project and for user flight logs):
- Row order of the SDI is the order of `SIGNALS`.
- Angles in degrees, rates in deg/s, airspeed in m/s (true airspeed).
- psi is the true heading in [0, 360); the stack stage unwraps it within a window.
- Gx, Gy, Gz are body-axis specific force in g, as an accelerometer reads it:
  Gz is about -1 g in level flight (JSBSim's `accelerations/n-pilot-*-norm`).
- x, y, z are local north-east-down position in metres from the flight's start, so z is
  positive down (the paper's Eq. 3).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Signal:
    name: str  # the paper's symbol, ASCII
    column: str  # column name in data files and flight logs, with its unit
    unit: str
    noise_std: float  # Table 2: standard deviation of Gaussian measurement noise, in `unit`
    group: str  # sensor group: ads (air data), gyro, attitude, accel, position


SIGNALS: tuple[Signal, ...] = (
    Signal("V", "V_mps", "m/s", 0.1, "ads"),
    Signal("alpha", "alpha_deg", "deg", 0.1, "ads"),
    Signal("beta", "beta_deg", "deg", 0.1, "ads"),
    Signal("p", "p_dps", "deg/s", 0.01, "gyro"),
    Signal("q", "q_dps", "deg/s", 0.01, "gyro"),
    Signal("r", "r_dps", "deg/s", 0.01, "gyro"),
    Signal("psi", "psi_deg", "deg", 0.01, "attitude"),
    Signal("theta", "theta_deg", "deg", 0.01, "attitude"),
    Signal("phi", "phi_deg", "deg", 0.01, "attitude"),
    Signal("Gx", "Gx_g", "g", 0.01, "accel"),
    Signal("Gy", "Gy_g", "g", 0.01, "accel"),
    Signal("Gz", "Gz_g", "g", 0.01, "accel"),
    Signal("x", "x_m", "m", 1.0, "position"),
    Signal("y", "y_m", "m", 1.0, "position"),
    Signal("z", "z_m", "m", 1.0, "position"),
)

NAMES: tuple[str, ...] = tuple(s.name for s in SIGNALS)
COLUMNS: tuple[str, ...] = tuple(s.column for s in SIGNALS)
N_SIGNALS = len(SIGNALS)
TIME_COLUMN = "time_s"
HEADING_ROW = NAMES.index("psi")


def row(name: str) -> int:
    """SDI row index of a signal given by its paper name (e.g. "beta")."""
    return NAMES.index(name)


def rows_of_group(group: str) -> tuple[int, ...]:
    return tuple(i for i, s in enumerate(SIGNALS) if s.group == group)


def true_column(column: str) -> str:
    """Column of the noise-free simulated value beside the measured one."""
    return f"true_{column}"
