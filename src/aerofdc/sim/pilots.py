"""Who flies the aircraft: an autopilot, a manual pilot, and a manual pilot flying circuits.

Every pilot reads the aircraft state and returns stick, pedal and throttle commands through
the same inner loops (pitch and bank attitude, airspeed), so the three differ only in how
they choose attitude targets:
- `autopilot`: altitude, heading and speed holds, with commanded changes every few minutes.
- `manual`: random pitch and bank targets held for a few seconds, pilot lag and stick noise,
  kept inside an altitude band.
- `lto`: the manual pilot flying landing/take-off cycles: take-off climb, circuit, approach
  down to ~50 ft above ground, go-around, repeated.

Units: metres, m/s, degrees, seconds. Commands are JSBSim's normalised controls: elevator
negative = nose up, aileron positive = roll right.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aerofdc.config import Flight

FT = 0.3048


@dataclass
class State:
    t: float  # s
    h_agl: float  # m
    vs: float  # m/s, climb positive
    V: float  # m/s true airspeed
    alpha: float
    beta: float
    theta: float
    phi: float
    psi: float  # deg, [0, 360)
    p: float  # deg/s
    q: float
    r: float


@dataclass
class Commands:
    elevator: float
    aileron: float
    rudder: float
    throttle: float


@dataclass
class Gains:
    """Inner-loop gains, per aircraft (normalised control per degree, per m/s)."""

    pitch_kp: float = 0.04
    pitch_ki: float = 0.02
    pitch_kd: float = 0.03  # per deg/s of q
    roll_kp: float = 0.02
    roll_ki: float = 0.005
    roll_kd: float = 0.015
    yaw_kr: float = 0.2  # rudder per deg/s of r (yaw damper)
    speed_kp: float = 0.05
    speed_ki: float = 0.005
    vs_kp: float = 0.3  # deg of pitch per m/s of climb-rate error
    vs_ki: float = 0.03  # deg of pitch per m of accumulated climb-rate error


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else min(x, hi)


def heading_error(target: float, psi: float) -> float:
    """Signed shortest turn from psi to target, deg in (-180, 180]."""
    return (target - psi + 180.0) % 360.0 - 180.0


class InnerLoops:
    """Attitude and airspeed tracking shared by all pilots."""

    def __init__(self, gains: Gains, dt: float, throttle0: float = 0.6):
        self.g, self.dt = gains, dt
        self.pitch_i = 0.0
        self.roll_i = 0.0
        self.throttle_i = throttle0
        self.gamma_i = 0.0  # pitch offset learnt by the climb-rate loop
        self.alpha_f: float | None = None  # low-passed alpha, the pitch-trim estimate

    def theta_for_climb(self, s: State, vs_cmd: float) -> float:
        """Pitch target that gives climb rate `vs_cmd` (m/s): alpha + gamma + learnt offset."""
        self.alpha_f = (
            s.alpha if self.alpha_f is None else self.alpha_f + 0.02 * (s.alpha - self.alpha_f)
        )
        gamma = math.degrees(math.asin(_clip(vs_cmd / max(s.V, 1.0), -0.5, 0.5)))
        e_vs = vs_cmd - s.vs
        self.gamma_i = _clip(self.gamma_i + self.g.vs_ki * e_vs * self.dt, -5, 5)
        return gamma + self.alpha_f + self.gamma_i + self.g.vs_kp * e_vs

    def __call__(self, s: State, theta_cmd: float, phi_cmd: float, v_cmd: float) -> Commands:
        g, dt = self.g, self.dt
        e_theta = theta_cmd - s.theta
        self.pitch_i = _clip(
            self.pitch_i + e_theta * dt, -20 / max(g.pitch_ki, 1e-6), 20 / max(g.pitch_ki, 1e-6)
        )
        elevator = -(g.pitch_kp * e_theta + g.pitch_ki * self.pitch_i - g.pitch_kd * s.q)
        e_phi = phi_cmd - s.phi
        self.roll_i = _clip(self.roll_i + e_phi * dt, -30, 30)
        aileron = g.roll_kp * e_phi + g.roll_ki * self.roll_i - g.roll_kd * s.p
        # Yaw damper against the rate a coordinated turn would not have.
        r_turn = math.degrees(9.81 * math.tan(math.radians(s.phi)) / max(s.V, 1.0))
        rudder = g.yaw_kr * (s.r - r_turn) * 0.1
        e_v = v_cmd - s.V
        self.throttle_i = _clip(self.throttle_i + g.speed_ki * e_v * dt, 0.0, 1.0)
        throttle = self.throttle_i + g.speed_kp * e_v
        return Commands(
            _clip(elevator, -1, 1),
            _clip(aileron, -1, 1),
            _clip(rudder, -1, 1),
            _clip(throttle, 0, 1),
        )


class StickNoise:
    """Ornstein-Uhlenbeck noise on stick and pedals: a human hand is never still."""

    def __init__(self, rng: np.random.Generator, std: float, tau_s: float, dt: float):
        self.rng, self.std, self.a = rng, std, math.exp(-dt / tau_s)
        self.b = std * math.sqrt(1 - self.a**2)
        self.x = np.zeros(3)

    def __call__(self) -> np.ndarray:
        if self.std <= 0:
            return self.x
        self.x = self.a * self.x + self.b * self.rng.standard_normal(3)
        return self.x


class Pilot:
    """Base: targets -> inner loops -> commands; subclasses choose the targets."""

    def __init__(self, cfg: Flight, gains: Gains, rng: np.random.Generator, dt: float, psi0: float):
        self.cfg, self.rng, self.dt = cfg, rng, dt
        self.loops = InnerLoops(gains, dt)
        self.noise = StickNoise(rng, cfg.stick_noise, cfg.stick_noise_tau_s, dt)
        self.altitude = float(cfg.altitude_m)
        self.heading = psi0
        self.speed = float(cfg.speed_mps)
        self.max_bank = float(cfg.max_bank_deg)

    def targets(self, s: State) -> tuple[float, float, float]:
        raise NotImplementedError

    def __call__(self, s: State) -> Commands:
        theta_cmd, phi_cmd, v_cmd = self.targets(s)
        c = self.loops(s, theta_cmd, phi_cmd, v_cmd)
        n = self.noise()
        c.elevator = _clip(c.elevator + n[0], -1, 1)
        c.aileron = _clip(c.aileron + n[1], -1, 1)
        c.rudder = _clip(c.rudder + n[2], -1, 1)
        return c

    def _hold(
        self, s: State, altitude: float, heading: float, vs_max: float
    ) -> tuple[float, float]:
        vs_cmd = _clip(0.08 * (altitude - s.h_agl), -vs_max, vs_max)
        theta_cmd = _clip(self.loops.theta_for_climb(s, vs_cmd), -10, 15)
        phi_cmd = _clip(1.2 * heading_error(heading, s.psi), -self.max_bank, self.max_bank)
        return theta_cmd, phi_cmd


class Autopilot(Pilot):
    """Altitude, heading and speed holds; new commanded values every `change_every_s`."""

    def __init__(
        self, cfg: Flight, gains: Gains, rng: np.random.Generator, dt: float, psi0: float
    ) -> None:
        super().__init__(cfg, gains, rng, dt, psi0)
        self.base_altitude, self.base_speed = self.altitude, self.speed
        self.next_change = self._interval()

    def _interval(self) -> float:
        lo, hi = self.cfg.change_every_s
        return float(self.rng.uniform(lo, hi))

    def targets(self, s: State) -> tuple[float, float, float]:
        if s.t >= self.next_change:
            self.next_change = s.t + self._interval()
            step = float(self.cfg.altitude_step_m)
            self.altitude = self.base_altitude + step * float(self.rng.integers(-2, 3))
            self.heading = (self.heading + float(self.rng.uniform(-90, 90))) % 360
            self.speed = self.base_speed * float(self.rng.uniform(0.92, 1.08))
        theta, phi = self._hold(s, self.altitude, self.heading, vs_max=float(self.cfg.vs_max_mps))
        return theta, phi, self.speed


class ManualPilot(Pilot):
    """Random pitch/bank targets held a few seconds, followed with lag, in an altitude band."""

    def __init__(
        self, cfg: Flight, gains: Gains, rng: np.random.Generator, dt: float, psi0: float
    ) -> None:
        super().__init__(cfg, gains, rng, dt, psi0)
        self.theta_offset, self.phi_target, self.next_change = 0.0, 0.0, 0.0
        self.theta_cmd = self.phi_cmd = 0.0

    def targets(self, s: State) -> tuple[float, float, float]:
        if s.t >= self.next_change:
            lo, hi = self.cfg.hold_s
            self.next_change = s.t + float(self.rng.uniform(lo, hi))
            self.theta_offset = float(self.rng.uniform(-1, 1)) * self.cfg.pitch_amp_deg
            self.phi_target = float(self.rng.uniform(-1, 1)) * self.max_bank
            if self.rng.uniform() < 0.05:
                self.speed = float(self.cfg.speed_mps) * float(self.rng.uniform(0.9, 1.1))
        band = float(self.cfg.altitude_band_m)
        # Pull back towards the band's middle: a pilot keeps away from the ground and ceiling.
        vs_cmd = _clip(0.02 * (self.altitude - s.h_agl), -5, 5) * (
            1 + abs(self.altitude - s.h_agl) / band
        )
        theta_trim = self.loops.theta_for_climb(s, vs_cmd)
        lag = self.dt / float(self.cfg.pilot_lag_s)
        self.theta_cmd += lag * (_clip(theta_trim + self.theta_offset, -10, 15) - self.theta_cmd)
        self.phi_cmd += lag * (self.phi_target - self.phi_cmd)
        return self.theta_cmd, self.phi_cmd, self.speed


class CircuitPilot(ManualPilot):
    """Landing/take-off cycles: climb, downwind, turn to final, approach, go-around."""

    def __init__(
        self, cfg: Flight, gains: Gains, rng: np.random.Generator, dt: float, psi0: float
    ) -> None:
        super().__init__(cfg, gains, rng, dt, psi0)
        self.runway = self.heading
        self.phase, self.phase_t = "climb", 0.0

    def _set(self, phase: str, t: float) -> None:
        self.phase, self.phase_t = phase, t

    def targets(self, s: State) -> tuple[float, float, float]:
        pattern = self.altitude
        decision = float(self.cfg.go_around_ft) * FT
        if self.phase == "climb" and s.h_agl > pattern - 15:
            self._set("downwind", s.t)
        elif (
            self.phase == "downwind"
            and s.t - self.phase_t > self.cfg.downwind_s
            and (abs(heading_error((self.runway + 180) % 360, s.psi)) < 5)
        ):
            self._set("base", s.t)
        elif self.phase == "base" and abs(heading_error(self.runway, s.psi)) < 5:
            self._set("approach", s.t)
        elif self.phase == "approach" and s.h_agl < decision + 3.0 * max(-s.vs, 0.0):
            # Go around with the sink rate in mind, so the lowest point is near `decision`.
            self._set("climb", s.t)
        if self.phase == "climb":
            altitude, heading, vs_max = pattern, self.runway, float(self.cfg.climb_mps)
        elif self.phase == "downwind":
            altitude, heading, vs_max = pattern, (self.runway + 180) % 360, 3.0
        elif self.phase == "base":
            altitude, heading, vs_max = pattern, self.runway, 3.0
        else:  # approach: a 3 degree path towards the ground, aimed below the decision height
            altitude, heading = 0.0, self.runway
            vs_max = s.V * math.tan(math.radians(float(self.cfg.glide_deg)))
        if self.phase == "approach":
            vs_cmd = -vs_max
            theta = _clip(self.loops.theta_for_climb(s, vs_cmd), -10, 15)
            phi = _clip(1.2 * heading_error(heading, s.psi), -self.max_bank, self.max_bank)
        else:
            theta, phi = self._hold(s, altitude, heading, vs_max)
        lag = self.dt / float(self.cfg.pilot_lag_s)
        self.theta_cmd += lag * (theta - self.theta_cmd)
        self.phi_cmd += lag * (phi - self.phi_cmd)
        return self.theta_cmd, self.phi_cmd, self.speed


PILOTS = {"autopilot": Autopilot, "manual": ManualPilot, "lto": CircuitPilot}
