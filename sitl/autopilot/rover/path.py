"""Track profiles of the rover's waypoint controller and their corner blend (pure).

ArduPilot Rover's ``AR_WPNav`` moves a position *target* along the straight track from the
leg's origin to its destination with a jerk-limited speed profile (``AP_Math/SCurve.cpp``:
accelerate, cruise at WP_SPEED, brake to rest at the destination). When the next waypoint is
known ("fast waypoint") the next leg's profile is started while this one brakes and the two
are added (``SCurve::advance_target_along_track``), which rounds the corner; the blend only
starts once the mid point of the turn it would make lies within the waypoint radius, is
slower than the legs' speed and needs less than the corner acceleration. The leg counts as
finished half way through that turn.

Simplification: ArduPilot's jerk segments are raised cosines limited by a snap of 15 m/s^4;
here they are constant-jerk segments (the same accelerations, jerk and speeds; the
profile is a few tenths of a second shorter). Everything is in local north/east metres.
"""

from __future__ import annotations

import bisect
import dataclasses
import math

__all__ = ["Leg", "Limits", "Profile", "advance_target", "half_brake_distance_m", "plan"]

Vec = tuple[float, float]


@dataclasses.dataclass(frozen=True)
class Limits:
    """Speed (m/s), acceleration (m/s^2) and jerk (m/s^3) of a track profile."""

    speed: float
    accel: float
    jerk: float


def _ramp(v0: float, v1: float, lim: Limits) -> list[tuple[float, float]]:
    """Constant-jerk segments ``(duration, jerk)`` changing the speed from ``v0`` to ``v1``."""
    dv = abs(v1 - v0)
    if dv < 1e-9:
        return []
    j = lim.jerk if v1 > v0 else -lim.jerk
    a, jm = lim.accel, lim.jerk
    if dv >= a * a / jm:
        tr = a / jm
        return [(tr, j), (dv / a - tr, 0.0), (tr, -j)]
    tj = math.sqrt(dv / jm)
    return [(tj, j), (tj, -j)]


def _ramp_time(v0: float, v1: float, lim: Limits) -> float:
    return sum(d for d, _ in _ramp(v0, v1, lim))


def _ramp_dist(v0: float, v1: float, lim: Limits) -> float:
    """Distance of a symmetric speed change: the mean speed times its duration."""
    return 0.5 * (v0 + v1) * _ramp_time(v0, v1, lim)


def half_brake_distance_m(speed: float, lim: Limits) -> float:
    """Distance covered in the second half (in time) of braking from ``speed`` to rest.

    The braking ramp is the mirror of speeding up from rest, so this is the distance of the
    first half of that: with ``tr = A/J`` and ``V >= A^2/J``, ``tr^3 J/6 + v1 tc/2 + A (tc/2)^2/2``
    where ``v1 = A^2/(2J)`` and ``tc = V/A - A/J``; else ``V^1.5 / (6 sqrt(J))``.
    """
    v, a, j = max(0.0, speed), lim.accel, lim.jerk
    if v <= 0.0:
        return 0.0
    if v >= a * a / j:
        tr, tc = a / j, v / a - a / j
        v1 = a * a / (2.0 * j)
        return j * tr ** 3 / 6.0 + v1 * tc / 2.0 + a * (tc / 2.0) ** 2 / 2.0
    return v ** 1.5 / (6.0 * math.sqrt(j))


@dataclasses.dataclass(frozen=True)
class Profile:
    """A 1-D motion along a track: constant-jerk segments from speed ``v0`` to rest.

    ``knots[i] = (t0, jerk, a0, v0, s0)`` is the state where segment ``i`` starts.
    """

    length: float
    speed: float  # the speed it cruises at (SCurve ``vel_max``)
    knots: tuple[tuple[float, float, float, float, float], ...]
    duration: float
    accel_end: float    # end of the first speed change (SCurve ``time_accel_end``)
    decel_start: float  # start of the final braking (SCurve ``time_decel_start``)

    def state(self, t: float) -> tuple[float, float, float]:
        """``(s, v, a)`` at time ``t`` (clamped to the profile)."""
        if not self.knots:
            return 0.0, 0.0, 0.0
        t = min(max(t, 0.0), self.duration)
        i = max(0, bisect.bisect_right([k[0] for k in self.knots], t) - 1)
        t0, j, a0, v0, s0 = self.knots[i]
        d = t - t0
        return (s0 + v0 * d + a0 * d * d / 2.0 + j * d ** 3 / 6.0,
                max(0.0, v0 + a0 * d + j * d * d / 2.0), a0 + j * d)


EMPTY = Profile(0.0, 0.0, (), 0.0, 0.0, 0.0)


def _dist(v0: float, vp: float, lim: Limits) -> float:
    return _ramp_dist(v0, vp, lim) + _ramp_dist(vp, 0.0, lim)


def plan(length: float, lim: Limits, v0: float = 0.0) -> Profile:
    """The profile over ``length`` metres starting at ``v0``, cruising at ``lim.speed``.

    A leg too short for the cruise speed peaks lower (found by bisection); a start speed
    that cannot stop within ``length`` just brakes (and overshoots), as SCurve would.
    """
    if length <= 1e-6 or lim.speed <= 0.0:
        return EMPTY
    vmax = lim.speed
    if _dist(v0, vmax, lim) <= length:
        vp = vmax
    elif v0 >= vmax or _ramp_dist(v0, 0.0, lim) >= length:
        vp = v0  # brake straight away
    else:
        lo, hi = v0, vmax
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if _dist(v0, mid, lim) <= length else (lo, mid)
        vp = lo
    up = _ramp(v0, vp, lim)
    down = _ramp(vp, 0.0, lim)
    cruise = max(0.0, length - _dist(v0, vp, lim)) / vp if vp > 0 else 0.0
    segs = up + [(cruise, 0.0)] + down
    knots = []
    t, a, v, s = 0.0, 0.0, v0, 0.0
    for dur, j in segs:
        knots.append((t, j, a, v, s))
        s += v * dur + a * dur * dur / 2.0 + j * dur ** 3 / 6.0
        v += a * dur + j * dur * dur / 2.0
        a += j * dur
        t += dur
    t_up = sum(d for d, _ in up)
    return Profile(length, vp, tuple(knots), t, t_up, t_up + cruise)


@dataclasses.dataclass
class Leg:
    """A straight leg from ``origin`` to ``origin + delta`` and the time elapsed on its profile.

    ``s0`` is how far along the leg the profile starts (non-zero after a speed change re-planned
    the rest of the leg from where the target was).
    """

    origin: Vec
    delta: Vec
    profile: Profile = EMPTY
    t: float = 0.0
    s0: float = 0.0

    @classmethod
    def between(cls, origin: Vec, dest: Vec, lim: Limits) -> Leg:
        """The leg ``origin`` -> ``dest`` planned from rest."""
        delta = (dest[0] - origin[0], dest[1] - origin[1])
        return cls(origin, delta, plan(math.hypot(*delta), lim))

    @property
    def length(self) -> float:
        """Length of the whole leg."""
        return math.hypot(*self.delta)

    @property
    def unit(self) -> Vec:
        """Unit vector along the leg ((0, 0) for an empty leg)."""
        n = self.length
        return (self.delta[0] / n, self.delta[1] / n) if n > 1e-9 else (0.0, 0.0)

    @property
    def finished(self) -> bool:
        """The target has reached the end of the profile."""
        return self.t >= self.profile.duration

    @property
    def remaining(self) -> float:
        """Time left on the profile."""
        return max(0.0, self.profile.duration - self.t)

    def at(self, t: float) -> tuple[Vec, Vec, Vec]:
        """Offset from the origin, velocity and acceleration of the target at time ``t``."""
        s, v, a = self.profile.state(t)
        s += self.s0
        u = self.unit
        return (s * u[0], s * u[1]), (v * u[0], v * u[1]), (a * u[0], a * u[1])

    def replan(self, lim: Limits) -> None:
        """New speed limits from the current state on (``SCurve::set_speed_max``); not once braking."""
        if self.finished or self.t >= self.profile.decel_start or not self.profile.knots:
            return
        s, v, _ = self.profile.state(self.t)
        self.s0 += s
        self.profile = plan(max(0.0, self.length - self.s0), lim, v0=v)
        self.t = 0.0


def _add(p: Vec, q: Vec) -> Vec:
    return p[0] + q[0], p[1] + q[1]


def advance_target(prev: Leg | None, this: Leg, nxt: Leg | None, wp_radius: float, accel_corner: float,
                   fast: bool, dt: float) -> tuple[Vec, Vec, Vec, bool]:
    """Move the target ``dt`` along the track (``SCurve::advance_target_along_track``).

    Returns the target position (absolute), velocity, acceleration, and whether this leg is
    finished (its target at the destination, or past the middle of the turn onto ``nxt``).
    """
    pos, vel, acc = this.origin, (0.0, 0.0), (0.0, 0.0)
    if prev is not None:  # a leg still braking into this one's origin
        prev.t = min(prev.t + dt, prev.profile.duration)
        p, v, a = prev.at(prev.t)
        pos = _add(pos, (p[0] - prev.delta[0], p[1] - prev.delta[1]))
        vel, acc = _add(vel, v), _add(acc, a)
    this.t = min(this.t + dt, this.profile.duration)
    p, v, a = this.at(this.t)
    pos, vel, acc = _add(pos, p), _add(vel, v), _add(acc, a)
    finished = this.finished
    if nxt is None:
        return pos, vel, acc, finished
    rem = this.remaining
    if fast and nxt.t == 0.0 and this.t >= this.profile.decel_start and rem <= nxt.profile.accel_end:
        if _blend_ok(this, nxt, rem, wp_radius, accel_corner):
            nxt.t = min(nxt.t + dt, nxt.profile.duration)
            pos, vel, acc = _plus_leg(nxt, pos, vel, acc)
    elif nxt.t > 0.0:
        nxt.t = min(nxt.t + dt, nxt.profile.duration)
        pos, vel, acc = _plus_leg(nxt, pos, vel, acc)
        if nxt.t >= this.remaining:
            finished = True  # past half way through the turn
    return pos, vel, acc, finished


def _plus_leg(leg: Leg, pos: Vec, vel: Vec, acc: Vec) -> tuple[Vec, Vec, Vec]:
    p, v, a = leg.at(leg.t)
    return _add(pos, p), _add(vel, v), _add(acc, a)


def _blend_ok(this: Leg, nxt: Leg, rem: float, wp_radius: float, accel_corner: float) -> bool:
    """The turn's mid point is within the radius, slower than both legs and within the corner accel."""
    p1, v1, a1 = this.at(this.t + rem / 2.0)
    p2, v2, a2 = nxt.at(rem / 2.0)
    turn_pos = (p1[0] - this.delta[0] + p2[0], p1[1] - this.delta[1] + p2[1])
    turn_vel = _add(v1, v2)
    turn_acc = _add(a1, a2)
    speed_min = min(this.profile.speed, nxt.profile.speed)
    return (math.hypot(*turn_pos) < wp_radius and math.hypot(*turn_vel) < speed_min
            and math.hypot(*turn_acc) < accel_corner)
