"""Kinematic copter and rover models (pure: state in, state out).

Not a flight-dynamics model: the copter's position controller is replaced by
rate- and acceleration-limited straight-line tracking, which is what a GCS can
observe (speeds, accelerations, acceptance radii, turn rates, attitude that
follows acceleration). The rover here is only its chassis (speed, grip, turn
radius); ArduPilot's waypoint controller that steers it is :mod:`sitl.autopilot.rover.nav`.
Units are SI; local frame north/east metres, altitude AMSL metres.
"""

from __future__ import annotations

import dataclasses
import math

from sitl.autopilot.geo import wrap_180, wrap_360

G_M_S2 = 9.80665


@dataclasses.dataclass
class Body:
    """Kinematic state of the simulated vehicle (local frame)."""

    north_m: float = 0.0
    east_m: float = 0.0
    alt_m: float = 0.0  # AMSL
    vn_m_s: float = 0.0
    ve_m_s: float = 0.0
    vd_m_s: float = 0.0  # down positive
    yaw_deg: float = 0.0
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_rate_deg_s: float = 0.0
    speed_m_s: float = 0.0  # rover forward speed (signed)

    @property
    def groundspeed_m_s(self) -> float:
        """Horizontal speed."""
        return math.hypot(self.vn_m_s, self.ve_m_s)


@dataclasses.dataclass(frozen=True)
class CopterLimits:
    """Copter speed/acceleration limits (from WPNAV_* parameters, SI units)."""

    speed_xy_m_s: float = 10.0
    speed_up_m_s: float = 2.5
    speed_down_m_s: float = 1.5
    accel_xy_m_s2: float = 2.5
    accel_z_m_s2: float = 1.0
    yaw_rate_deg_s: float = 60.0
    angle_max_deg: float = 30.0


@dataclasses.dataclass(frozen=True)
class RoverLimits:
    """What the rover's chassis can do: ATC_ACCEL_MAX/ATC_DECEL_MAX, ATC_TURN_MAX_G (grip),
    TURN_RADIUS (the tightest circle of a car-like rover) and whether it is skid-steered."""

    accel_m_s2: float = 1.0
    decel_m_s2: float = 1.0
    turn_max_g: float = 0.6
    turn_radius_m: float = 0.9
    skid: bool = False


def _shape(dist: float, vmax: float, accel: float) -> float:
    """Speed that lets the vehicle stop at ``dist`` with ``accel`` (sqrt controller)."""
    if dist <= 0.0:
        return 0.0
    return min(vmax, math.sqrt(2.0 * accel * dist), 1.5 * dist)


def copter_step(b: Body, dt: float, target: tuple[float, float, float] | None, lim: CopterLimits,
                *, face_target: bool, wind_ne_m_s: tuple[float, float] = (0.0, 0.0),
                vz_override_m_s: float | None = None, wobble: tuple[float, float] = (0.0, 0.0),
                ground_alt_m: float = 0.0) -> None:
    """Advance a copter by ``dt`` towards ``target`` (north, east, alt AMSL) or hold.

    ``vz_override_m_s`` (down positive) replaces the vertical controller (used for
    landing). ``wind_ne_m_s`` is the part of the wind the position controller has
    not rejected; it drifts the vehicle and tilts it. ``wobble`` adds a small
    (roll, pitch) oscillation in degrees.
    """
    if target is None:
        target = (b.north_m, b.east_m, b.alt_m)
    dn, de = target[0] - b.north_m, target[1] - b.east_m
    dist = math.hypot(dn, de)
    v = _shape(dist, lim.speed_xy_m_s, lim.accel_xy_m_s2)
    want_n, want_e = (dn / dist * v, de / dist * v) if dist > 1e-6 else (0.0, 0.0)
    dvn, dve = want_n - b.vn_m_s, want_e - b.ve_m_s
    dv = math.hypot(dvn, dve)
    max_dv = lim.accel_xy_m_s2 * dt
    if dv > max_dv:
        dvn, dve = dvn / dv * max_dv, dve / dv * max_dv
    an, ae = dvn / dt, dve / dt
    b.vn_m_s += dvn
    b.ve_m_s += dve
    # vertical
    if vz_override_m_s is not None:
        want_d = vz_override_m_s
    else:
        dz = target[2] - b.alt_m
        up = _shape(abs(dz), lim.speed_up_m_s if dz > 0 else lim.speed_down_m_s, lim.accel_z_m_s2)
        want_d = -up if dz > 0 else up
    ddz = max(-lim.accel_z_m_s2 * dt, min(lim.accel_z_m_s2 * dt, want_d - b.vd_m_s))
    b.vd_m_s += ddz
    b.north_m += (b.vn_m_s + wind_ne_m_s[0]) * dt
    b.east_m += (b.ve_m_s + wind_ne_m_s[1]) * dt
    b.alt_m -= b.vd_m_s * dt
    if b.alt_m <= ground_alt_m:
        b.alt_m = ground_alt_m
        b.vd_m_s = min(0.0, b.vd_m_s)
    _copter_yaw(b, dt, dn, de, dist, lim, face_target)
    _copter_attitude(b, an, ae, wind_ne_m_s, lim, wobble)


def _copter_yaw(b: Body, dt: float, dn: float, de: float, dist: float, lim: CopterLimits,
                face_target: bool) -> None:
    rate = 0.0
    if face_target and dist > 2.0:
        want = math.degrees(math.atan2(de, dn))
        err = wrap_180(want - b.yaw_deg)
        rate = max(-lim.yaw_rate_deg_s, min(lim.yaw_rate_deg_s, 2.0 * err))
    b.yaw_rate_deg_s = rate
    b.yaw_deg = wrap_360(b.yaw_deg + rate * dt)


def _copter_attitude(b: Body, an: float, ae: float, wind: tuple[float, float], lim: CopterLimits,
                     wobble: tuple[float, float]) -> None:
    yaw = math.radians(b.yaw_deg)
    cy, sy = math.cos(yaw), math.sin(yaw)
    # air-relative velocity needs a drag-balancing tilt (~1 deg per m/s)
    avn, ave = b.vn_m_s - wind[0] * 4.0, b.ve_m_s - wind[1] * 4.0
    fwd_a, right_a = an * cy + ae * sy, -an * sy + ae * cy
    fwd_v, right_v = avn * cy + ave * sy, -avn * sy + ave * cy
    pitch = -math.degrees(math.atan2(fwd_a, G_M_S2)) - 1.0 * fwd_v
    roll = math.degrees(math.atan2(right_a, G_M_S2)) + 1.0 * right_v
    m = lim.angle_max_deg
    b.roll_deg = max(-m, min(m, roll)) + wobble[0]
    b.pitch_deg = max(-m, min(m, pitch)) + wobble[1]


def rover_step(b: Body, dt: float, speed_m_s: float, turn_rate_deg_s: float, lim: RoverLimits) -> None:
    """Drive a rover for ``dt`` at the commanded forward speed and turn rate, within its chassis.

    The speed changes at most by the acceleration/deceleration limits; the turn rate is
    bounded by the grip (``ATC_TURN_MAX_G * g / speed``) and, for a car-like (Ackermann)
    rover, by ``speed / TURN_RADIUS``: it cannot turn on the spot. A skid-steered rover can.
    """
    ds = speed_m_s - b.speed_m_s
    acc = lim.accel_m_s2 if abs(speed_m_s) > abs(b.speed_m_s) else lim.decel_m_s2
    b.speed_m_s += max(-acc * dt, min(acc * dt, ds))
    v = abs(b.speed_m_s)
    rmax = math.degrees(lim.turn_max_g * G_M_S2 / v) if v > 1e-6 else math.inf
    if not lim.skid:
        rmax = min(rmax, math.degrees(v / max(lim.turn_radius_m, 0.05)))
    b.yaw_rate_deg_s = max(-rmax, min(rmax, turn_rate_deg_s))
    b.yaw_deg = wrap_360(b.yaw_deg + b.yaw_rate_deg_s * dt)
    yaw = math.radians(b.yaw_deg)
    b.vn_m_s = b.speed_m_s * math.cos(yaw)
    b.ve_m_s = b.speed_m_s * math.sin(yaw)
    b.vd_m_s = 0.0
    b.north_m += b.vn_m_s * dt
    b.east_m += b.ve_m_s * dt
    b.roll_deg = 0.0
    b.pitch_deg = 0.0
