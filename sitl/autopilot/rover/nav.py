"""The rover's waypoint navigation: ArduPilot Rover's ``AR_WPNav`` + ``AR_PosControl`` (pure).

What ArduPilot does (Rover 4.5, ``libraries/AR_WPNav/AR_WPNav.cpp``):

* ``set_desired_location(dest, next)``: if the controller was not running (no ``update`` for
  100 ms: AUTO just entered, a mode change, a mission restart) or the previous destination was
  not reached (an interrupted leg, "Auto mission changed, restarted command", a new GUIDED
  target), origin and destination are first reset to the *stopping point* (the vehicle's
  position plus its braking distance along its velocity). Then the old destination becomes
  the origin: the vehicle tracks the straight segment origin -> destination. With a next
  destination (``ModeAuto::do_nav_wp``: a next nav command exists and this one has no hold
  time) the next leg is planned too and the waypoint is "fast": the corner is blended
  (:mod:`sitl.autopilot.rover.path`) unless the turn there would be a pivot turn.
* ``update``: the target moves along the track (``advance_wp_target_along_track``), slowed
  by ``_track_scalar_dt`` when the vehicle lags it; ``AR_PosControl`` turns target position,
  velocity and acceleration into a forward speed and a lateral acceleration, hence a turn
  rate ``lat_accel / max(|speed|, 1 m/s)``; the steering controller limits that turn rate to
  ATC_STR_RAT_MAX and its change to ATC_STR_ACC_MAX.
* reached: a fast waypoint once the target is half way through the turn; otherwise once
  the target has arrived and the vehicle is within WP_RADIUS or past the line through the
  destination square to the track.
* reversed (DO_SET_REVERSE 1, as a mission item or a command): ``AR_PosControl`` asks for a
  negative speed (``MIN(-abs_des_speed_min, forward part of the target velocity)``) and the turn
  rate is the lateral acceleration over that signed speed, so the vehicle backs along the track;
  a pivot aims its tail at the destination. ``AR_WPNav::init`` keeps the direction.
* pivot turns (``AR_PivotTurn``, skid steering only): when a leg starts (not from a fast
  waypoint) with a heading error over WP_PIVOT_ANGLE, or the corner ahead turns more than
  WP_PIVOT_ANGLE (then the waypoint is not fast: the vehicle stops on it), the vehicle brakes
  to a stop, turns on the spot at up to WP_PIVOT_RATE until within 5 deg, waits WP_PIVOT_DELAY,
  then drives the leg.

:func:`max_corner_cut_m` and :func:`max_corner_overshoot_m` are the bounds the GCS needs to keep
the rover on a road (formulas in ``docs/sitl.md``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping

from sitl.autopilot.geo import wrap_180
from sitl.autopilot.physics import G_M_S2, Body
from sitl.autopilot.rover.path import Leg, Limits, Vec, advance_target, half_brake_distance_m

__all__ = ["NavParams", "WPNav", "max_corner_cut_m", "max_corner_overshoot_m", "nav_init", "nav_stop", "nav_update", "set_desired_location"]

TIMEOUT_S = 0.1           # AR_WPNAV_TIMEOUT_MS
POS_P = 0.2               # AR_POSCON_POS_P
VEL_P = 1.0               # AR_POSCON_VEL_P
STEER_SPEED_MIN = 1.0     # AR_ATTCONTROL_STEER_SPEED_MIN
PIVOT_ACCURACY_DEG = 5.0  # AR_PIVOT_ANGLE_ACCURACY
SPEED_MIN = 0.05          # AR_WPNAV_SPEED_MIN
SPEED_UPDATE_S = 0.5      # AR_WPNAV_SPEED_UPDATE_MIN_MS
CUT_MARGIN_M = 0.25       # the vehicle's lag inside the target's rounded corner (measured, docs/sitl.md)
LINE_TOL_M = 0.05         # the vehicle's distance from a straight leg it is tracking (measured < 0.03)
OVERSHOOT_MARGIN_M = 0.35  # steering rate/accel limits widening a tight turn (measured, docs/sitl.md)
SKID_LEFT, SKID_RIGHT = 73, 74  # SERVOn_FUNCTION ThrottleLeft / ThrottleRight


@dataclasses.dataclass(frozen=True)
class NavParams:
    """The parameters the rover's navigation reads (ArduPilot names in the comments)."""

    speed: float = 2.0          # WP_SPEED (DO_CHANGE_SPEED, RTL_SPEED in RTL)
    accel: float = 1.0          # ATC_ACCEL_MAX
    decel: float = 0.0          # ATC_DECEL_MAX (0: ATC_ACCEL_MAX)
    wp_accel: float = 0.0       # WP_ACCEL (0: ATC_ACCEL_MAX)
    wp_jerk: float = 0.0        # WP_JERK (0: the acceleration's value)
    radius: float = 3.0         # WP_RADIUS (rover.parm)
    turn_radius: float = 0.9    # TURN_RADIUS
    turn_max_g: float = 0.6     # ATC_TURN_MAX_G
    steer_rate_max: float = 120.0   # ATC_STR_RAT_MAX deg/s
    steer_accel_max: float = 120.0  # ATC_STR_ACC_MAX deg/s/s
    steer_ang_p: float = 2.0    # ATC_STR_ANG_P
    skid: bool = False          # SERVOn_FUNCTION 73 and 74 (AP_MotorsUGV::have_skid_steering)
    pivot_angle: float = 60.0   # WP_PIVOT_ANGLE
    pivot_rate: float = 60.0    # WP_PIVOT_RATE deg/s
    pivot_delay: float = 0.0    # WP_PIVOT_DELAY s

    @classmethod
    def from_params(cls, get: Callable[[str], float], speed: float | None = None) -> NavParams:
        """Read a parameter table (``get(name)``); ``speed`` overrides WP_SPEED."""
        functions = {int(get(f"SERVO{n}_FUNCTION")) for n in range(1, 17)}
        return cls(speed=max(SPEED_MIN, get("WP_SPEED") if speed is None else speed),
                   accel=get("ATC_ACCEL_MAX"), decel=get("ATC_DECEL_MAX"), wp_accel=get("WP_ACCEL"),
                   wp_jerk=get("WP_JERK"), radius=get("WP_RADIUS"), turn_radius=get("TURN_RADIUS"),
                   turn_max_g=get("ATC_TURN_MAX_G"), steer_rate_max=get("ATC_STR_RAT_MAX"),
                   steer_accel_max=get("ATC_STR_ACC_MAX"), steer_ang_p=get("ATC_STR_ANG_P"),
                   skid={SKID_LEFT, SKID_RIGHT} <= functions, pivot_angle=get("WP_PIVOT_ANGLE"),
                   pivot_rate=get("WP_PIVOT_RATE"), pivot_delay=get("WP_PIVOT_DELAY"))

    @property
    def decel_max(self) -> float:
        """``AR_AttitudeControl::get_decel_max``."""
        return self.decel if self.decel > 0 else self.accel

    @property
    def path_limits(self) -> Limits:
        """Speed, acceleration and jerk of the track profiles (``AR_WPNav::init``)."""
        atc = min(self.accel, self.decel_max)
        atc = atc if atc > 0 else 20.0  # AR_WPNAV_ACCEL_MAX: no limit set
        accel = min(self.wp_accel, atc) if self.wp_accel > 0 else atc
        return Limits(self.speed, accel, self.wp_jerk if self.wp_jerk > 0 else accel)

    @property
    def lat_accel_max(self) -> float:
        """``get_turn_lat_accel_max``: ATC_TURN_MAX_G in m/s^2."""
        return self.turn_max_g * G_M_S2

    @property
    def turn_radius_eff(self) -> float:
        """``set_turn_params``: a skid-steering vehicle can pivot, so its turn radius is 0."""
        return 0.0 if self.skid else self.turn_radius

    @property
    def wp_radius(self) -> float:
        """The corner-blend radius ``MAX(WP_RADIUS, _turn_radius)``."""
        return max(self.radius, self.turn_radius_eff)

    def pivot_would_activate(self, yaw_change_deg: float) -> bool:
        """``AR_PivotTurn::would_activate``."""
        return self.skid and self.pivot_angle > PIVOT_ACCURACY_DEG and abs(wrap_180(yaw_change_deg)) > self.pivot_angle


@dataclasses.dataclass
class WPNav:
    """State of the waypoint controller, position controller and steering/speed limiters."""

    origin: Vec = (0.0, 0.0)
    destination: Vec = (0.0, 0.0)
    valid: bool = False
    prev: Leg | None = None
    this: Leg | None = None
    next: Leg | None = None
    fast: bool = False
    pivot_at_next: bool = False
    reached: bool = False
    last_update_s: float = -math.inf
    track_scalar: float = 1.0
    speed: float = 0.0
    last_speed_change_s: float = -math.inf
    pivot_active: bool = False
    pivot_delay_start_s: float | None = None
    target_pos: Vec = (0.0, 0.0)
    target_vel: Vec = (0.0, 0.0)
    target_acc: Vec = (0.0, 0.0)
    desired_speed: float = 0.0
    turn_rate: float = 0.0  # rad/s, after the steering limits
    crosstrack_m: float = 0.0
    reversed: bool = False  # DO_SET_REVERSE 1: drive backwards (``AR_WPNav::set_reversed``)

    def is_active(self, now: float) -> bool:
        """``update`` ran in the last 100 ms."""
        return now - self.last_update_s < TIMEOUT_S


def _bearing_deg(a: Vec, b: Vec) -> float:
    return math.degrees(math.atan2(b[1] - a[1], b[0] - a[0]))


def _pos(b: Body) -> Vec:
    return b.north_m, b.east_m


def _stopping_point(b: Body, p: NavParams) -> Vec:
    """``AR_WPNav::get_stopping_location``: position + braking distance along the velocity."""
    v = math.hypot(b.vn_m_s, b.ve_m_s)
    if v <= 0.0:
        return _pos(b)
    d = 0.5 * v * v / p.decel_max
    return b.north_m + b.vn_m_s / v * d, b.east_m + b.ve_m_s / v * d


def _pivot_check(nav: WPNav, heading_deg: float, yaw_deg: float, p: NavParams, now: float,
                 force: bool = False) -> None:
    """``AR_PivotTurn::check_activation``."""
    if not p.skid or p.pivot_angle <= PIVOT_ACCURACY_DEG:
        nav.pivot_active = False
        return
    err = abs(wrap_180(heading_deg - yaw_deg))
    if err > p.pivot_angle or force:
        nav.pivot_active, nav.pivot_delay_start_s = True, None
        return
    if nav.pivot_active and err < PIVOT_ACCURACY_DEG and nav.pivot_delay_start_s is None:
        nav.pivot_delay_start_s = now
    if nav.pivot_delay_start_s is not None and now - nav.pivot_delay_start_s >= min(60.0, max(0.0, p.pivot_delay)):
        nav.pivot_active, nav.pivot_delay_start_s = False, None


def set_desired_location(nav: WPNav, b: Body, dest: Vec, next_dest: Vec | None, p: NavParams,
                         now: float) -> None:
    """Start a leg to ``dest`` (``AR_WPNav::set_desired_location``)."""
    lim = p.path_limits
    if not nav.is_active(now) or not nav.reached or not nav.valid:
        nav.origin = nav.destination = _stopping_point(b, p)
        nav.prev = nav.this = nav.next = None
        nav.valid = True
        nav.speed = lim.speed
    nav.prev = nav.this
    nav.origin, nav.destination = nav.destination, dest
    nav.reached = False
    if not nav.fast:
        nav.pivot_active = False
        _pivot_check(nav, _bearing_deg(_pos(b), dest) + (180.0 if nav.reversed else 0.0), b.yaw_deg, p, now,
                     force=nav.pivot_at_next)
    lim = Limits(nav.speed, lim.accel, lim.jerk)
    if nav.fast and nav.next is not None and not nav.next.finished:
        nav.this = nav.next
    else:
        nav.this = Leg.between(nav.origin, dest, lim)
    nav.next, nav.fast, nav.pivot_at_next = None, False, False
    if next_dest is not None:
        corner = wrap_180(_bearing_deg(dest, next_dest) - _bearing_deg(nav.origin, dest))
        nav.pivot_at_next = p.pivot_would_activate(corner)
        if not nav.pivot_at_next:
            nav.next = Leg.between(dest, next_dest, lim)
            nav.fast = True


def _update_speed(nav: WPNav, p: NavParams, now: float) -> None:
    """``update_speed_max``: a new WP_SPEED / DO_CHANGE_SPEED re-plans this and the next leg (2 Hz)."""
    lim = p.path_limits
    if math.isclose(lim.speed, nav.speed) or now - nav.last_speed_change_s < SPEED_UPDATE_S:
        return
    nav.speed, nav.last_speed_change_s = lim.speed, now
    if nav.this is not None:
        nav.this.replan(lim)
    if nav.next is not None and nav.next.t == 0.0:
        nav.next.replan(lim)


def _advance(nav: WPNav, b: Body, dt: float, p: NavParams) -> None:
    """``advance_wp_target_along_track`` and the reached check."""
    assert nav.this is not None
    lim = p.path_limits
    speed_t = math.hypot(*nav.target_vel)
    scaler = 1.0
    if speed_t > 0.0:
        d = (nav.target_vel[0] / speed_t, nav.target_vel[1] / speed_t)
        err = (nav.target_pos[0] - b.north_m) * d[0] + (nav.target_pos[1] - b.east_m) * d[1]
        track_vel = b.vn_m_s * d[0] + b.ve_m_s * d[1]
        scaler = min(1.0, max(0.0, 0.05 + (track_vel - POS_P * err) / speed_t))
    tc = lim.accel / lim.jerk if lim.jerk > 0 else 1.0
    nav.track_scalar += (scaler - nav.track_scalar) * min(1.0, dt / tc)
    pos, vel, acc, finished = advance_target(nav.prev, nav.this, nav.next, p.wp_radius, p.lat_accel_max,
                                             nav.fast, nav.track_scalar * dt)
    nav.target_pos, nav.target_vel, nav.target_acc = pos, vel, acc
    if nav.reached or not finished:
        return
    if nav.fast:
        nav.reached = True
        return
    near = math.hypot(nav.destination[0] - b.north_m, nav.destination[1] - b.east_m) <= p.radius
    nav.reached = near or _past_finish_line(nav.origin, nav.destination, _pos(b))


def _past_finish_line(origin: Vec, dest: Vec, pos: Vec) -> bool:
    """``Location::past_interval_finish_line``: the fraction along origin->dest is >= 1."""
    dn, de = dest[0] - origin[0], dest[1] - origin[1]
    n2 = dn * dn + de * de
    if n2 < 1e-12:
        return True
    return ((pos[0] - origin[0]) * dn + (pos[1] - origin[1]) * de) / n2 >= 1.0


def _speed_limited(nav: WPNav, want: float, dt: float, p: NavParams) -> float:
    """``get_desired_speed_accel_limited``: ATC_ACCEL_MAX speeding up, ATC_DECEL_MAX slowing."""
    cur = nav.desired_speed
    slowing = abs(want) < abs(cur) or (want * cur < 0)
    a = p.decel_max if slowing else p.accel
    if a > 0:
        want = min(cur + a * dt, max(cur - a * dt, want))
    nav.desired_speed = want
    return want


def _steer(nav: WPNav, rate: float, dt: float, p: NavParams) -> float:
    """``get_steering_out_rate`` limits: ATC_STR_ACC_MAX on the change, ATC_STR_RAT_MAX on the rate."""
    if p.steer_accel_max > 0:
        step = math.radians(p.steer_accel_max) * dt
        rate = min(nav.turn_rate + step, max(nav.turn_rate - step, rate))
    if p.steer_rate_max > 0:
        m = math.radians(p.steer_rate_max)
        rate = min(m, max(-m, rate))
    nav.turn_rate = rate
    return rate


def _pos_control(nav: WPNav, b: Body, dt: float, p: NavParams) -> tuple[float, float]:
    """``AR_PosControl::update``: target -> forward speed and turn rate (rad/s)."""
    en, ee = nav.target_pos[0] - b.north_m, nav.target_pos[1] - b.east_m
    vn, ve = POS_P * en, POS_P * ee
    vmax = max(nav.speed, SPEED_MIN)
    m = math.hypot(vn, ve)
    if m > vmax:
        vn, ve = vn / m * vmax, ve / m * vmax
    vn, ve = vn + nav.target_vel[0], ve + nav.target_vel[1]
    m = math.hypot(vn, ve)
    if m > vmax:
        vn, ve = vn / m * vmax, ve / m * vmax
    an = VEL_P * (vn - b.vn_m_s) + nav.target_acc[0]
    ae = VEL_P * (ve - b.ve_m_s) + nav.target_acc[1]
    yaw = math.radians(b.yaw_deg)
    fwd, right = (math.cos(yaw), math.sin(yaw)), (-math.sin(yaw), math.cos(yaw))
    turn_speed_min = math.sqrt(max(0.0, p.lat_accel_max * 0.5 * p.turn_radius_eff))
    abs_min = min(math.hypot(vn, ve), turn_speed_min)
    along = vn * fwd[0] + ve * fwd[1]
    des = min(-abs_min, along) if nav.reversed else max(abs_min, along)  # reversed: negative speed
    speed = _speed_limited(nav, des, dt, p)
    lat = an * right[0] + ae * right[1]
    # get_turn_rate_from_lat_accel: lat / speed, |speed| at least 1 m/s, keeping its sign
    steer_speed = speed if abs(speed) >= STEER_SPEED_MIN else math.copysign(STEER_SPEED_MIN, speed if speed else 1.0)
    return speed, lat / steer_speed


def nav_update(nav: WPNav, b: Body, dt: float, p: NavParams, now: float) -> tuple[float, float]:
    """One ``AR_WPNav::update`` + steering: returns (desired speed m/s, turn rate rad/s)."""
    if not nav.is_active(now):
        nav.desired_speed = b.speed_m_s
        nav.turn_rate = math.radians(b.yaw_rate_deg_s)
        nav.track_scalar = 1.0
        nav.target_pos, nav.target_vel, nav.target_acc = nav.origin, (0.0, 0.0), (0.0, 0.0)
    nav.last_update_s = now
    _update_speed(nav, p, now)
    if not nav.pivot_active:
        _advance(nav, b, dt, p)
    nav.crosstrack_m = _crosstrack(nav, _pos(b))
    if nav.pivot_active:
        speed = _speed_limited(nav, 0.0, dt, p)
        rate = 0.0
        if speed == 0.0:
            heading = _bearing_deg(_pos(b), nav.destination) + (180.0 if nav.reversed else 0.0)
            err = math.radians(wrap_180(heading - b.yaw_deg))
            m = math.radians(p.pivot_rate) if p.pivot_rate > 0 else math.inf
            rate = min(m, max(-m, p.steer_ang_p * err))
            _pivot_check(nav, heading, b.yaw_deg, p, now)
        return speed, _steer(nav, rate, dt, p)
    speed, rate = _pos_control(nav, b, dt, p)
    return speed, _steer(nav, rate, dt, p)


def nav_init(nav: WPNav) -> None:
    """``AR_WPNav::init`` (a mode that drives to waypoints is entered): no corner, no pivot pending."""
    nav.reached = nav.fast = nav.pivot_at_next = nav.pivot_active = False
    nav.valid = False


def nav_stop(nav: WPNav, b: Body, dt: float, p: NavParams) -> tuple[float, float]:
    """``Mode::stop_vehicle``: brake at ATC_DECEL_MAX, steering back to straight, no turn once stopped.

    The speed limiter restarts from the vehicle's own speed when the two differ (as after the
    world held the vehicle: ``get_desired_speed_accel_limited`` restarts when not called recently).
    """
    if abs(nav.desired_speed - b.speed_m_s) > 0.5:
        nav.desired_speed = b.speed_m_s
    speed = _speed_limited(nav, 0.0, dt, p)
    if speed == 0.0:
        nav.turn_rate = 0.0
        return 0.0, 0.0
    return speed, _steer(nav, 0.0, dt, p)


def _crosstrack(nav: WPNav, pos: Vec) -> float:
    """``calc_crosstrack_error``: signed distance from the origin->destination line (m)."""
    dn, de = nav.destination[0] - nav.origin[0], nav.destination[1] - nav.origin[1]
    n = math.hypot(dn, de)
    if n < 1e-6:
        return math.hypot(pos[0] - nav.destination[0], pos[1] - nav.destination[1])
    vn, ve = pos[0] - nav.origin[0], pos[1] - nav.origin[1]
    return (vn * de - ve * dn) / n


def _as_params(params: NavParams | Mapping[str, float] | None) -> NavParams:
    return params if isinstance(params, NavParams) else _params_from_mapping(params or {})


def max_corner_cut_m(speed: float, turn_deg: float, params: NavParams | Mapping[str, float] | None = None) -> float:
    """How far inside a waypoint the rover passes at most, turning ``turn_deg`` at ``speed``.

    ``params`` is a :class:`NavParams` or a mapping of ArduPilot names (missing names take
    the defaults). The target's corner apex lies ``2 d sin(theta/2)`` from the waypoint, ``d``
    being the distance covered in the second half of braking from ``speed``
    (:func:`~sitl.autopilot.rover.path.half_brake_distance_m`), but never beyond the blend radius
    ``max(WP_RADIUS, TURN_RADIUS)`` (the blend waits until its mid point is that close); the
    vehicle follows it at most :data:`CUT_MARGIN_M` further inside. A skid-steering rover
    turning more than WP_PIVOT_ANGLE stops on the waypoint and pivots: no cut but the margin.
    """
    p = _as_params(params)
    theta = abs(wrap_180(turn_deg))
    if theta < 1e-9:
        return 0.0
    if p.pivot_would_activate(theta):
        return CUT_MARGIN_M
    lim = p.path_limits
    d = half_brake_distance_m(speed if speed > 0 else lim.speed, lim)
    return min(2.0 * d * math.sin(math.radians(theta) / 2.0), p.wp_radius) + CUT_MARGIN_M


def max_corner_overshoot_m(speed: float, turn_deg: float,
                           params: NavParams | Mapping[str, float] | None = None) -> float:
    """How far outside the two legs a turn of ``turn_deg`` at ``speed`` carries the rover at most.

    A car-like rover cannot turn tighter than ``r = max(TURN_RADIUS, v/ATC_STR_RAT_MAX,
    v^2/(ATC_TURN_MAX_G g))`` at the speed ``v = min(speed, sqrt(ATC_TURN_MAX_G g TURN_RADIUS/2))``
    it keeps through a sharp turn (``AR_PosControl``'s minimum turn speed); turning ``theta``
    on such a circle ends ``r (1 - cos theta)`` beyond the next leg's line. The steering's rate
    and acceleration limits (it takes ATC_STR_RAT_MAX/ATC_STR_ACC_MAX to wind the steering in)
    widen tight turns: ``OVERSHOOT_MARGIN_M (1 - cos theta)^2`` more covers them (measured up
    to hairpins, docs/sitl.md), plus :data:`LINE_TOL_M` of plain tracking error. A pivot turn stops on the waypoint: only the stop's overshoot.
    """
    p = _as_params(params)
    theta = abs(wrap_180(turn_deg))
    if theta < 1e-9:
        return 0.0
    if p.pivot_would_activate(theta):
        return CUT_MARGIN_M
    v = speed if speed > 0 else p.speed
    floor = math.sqrt(p.lat_accel_max * 0.5 * p.turn_radius_eff)
    if floor > 0:
        v = min(v, floor)
    rate = math.radians(p.steer_rate_max) if p.steer_rate_max > 0 else math.inf
    r = max(p.turn_radius_eff, v / rate, v * v / p.lat_accel_max)
    k = 1.0 - math.cos(math.radians(theta))
    return k * r + OVERSHOOT_MARGIN_M * k * k + LINE_TOL_M


def _params_from_mapping(m: Mapping[str, float]) -> NavParams:
    d = NavParams()
    g = {"WP_SPEED": d.speed, "ATC_ACCEL_MAX": d.accel, "ATC_DECEL_MAX": d.decel, "WP_ACCEL": d.wp_accel,
         "WP_JERK": d.wp_jerk, "WP_RADIUS": d.radius, "TURN_RADIUS": d.turn_radius,
         "ATC_TURN_MAX_G": d.turn_max_g, "ATC_STR_RAT_MAX": d.steer_rate_max,
         "ATC_STR_ACC_MAX": d.steer_accel_max, "ATC_STR_ANG_P": d.steer_ang_p,
         "WP_PIVOT_ANGLE": d.pivot_angle, "WP_PIVOT_RATE": d.pivot_rate, "WP_PIVOT_DELAY": d.pivot_delay}
    g.update({k: float(v) for k, v in m.items()})
    return NavParams.from_params(lambda name: g.get(name, 0.0))
