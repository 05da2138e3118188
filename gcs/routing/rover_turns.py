"""How an ArduPilot rover rounds a mission item: how far it cuts inside the corner and swings outside.

ArduPilot Rover (``AR_WPNav`` with its S-curve path, ``SCurve::advance_target_along_track``)
starts the next leg while it brakes on the current one, so the corner is rounded; a car-like
rover (no pivot turns) also swings outside a sharp turn, since it cannot turn tighter than
``TURN_RADIUS``. The bounds below are the ones ``docs/sitl.md`` derives ("How far a corner is
cut"), copied here because ``gcs`` does not import ``sitl``:

* ``d`` = the distance covered in the second half (in time) of braking from ``V`` with jerk ``J``
  and acceleration ``A``; ``cut = min(2 d sin(θ/2), R_wp) + 0.25`` m towards the inside;
* ``out = (1 - cos θ) r + 0.35 (1 - cos θ)² + 0.05`` m beyond the legs, with ``r`` the turn radius
  at the speed the rover can turn at.

At WP_SPEED 2 m/s and ArduPilot's rover defaults a 90° corner is cut by 1.02 m and swung 1.30 m
outside; 15° by 0.39 / 0.08 m.
"""

from __future__ import annotations

import dataclasses
import math

__all__ = ["RoverTurnParams", "corner_cut_m", "corner_out_m"]

G = 9.80665


@dataclasses.dataclass(frozen=True, kw_only=True)
class RoverTurnParams:
    """The rover's parameters that shape its corners (ArduPilot names; defaults: rover.parm)."""

    wp_speed_m_s: float = 2.0      # WP_SPEED
    accel_m_s2: float = 1.0        # ATC_ACCEL_MAX (WP_ACCEL)
    jerk_m_s3: float = 1.0         # WP_JERK (0: the acceleration)
    wp_radius_m: float = 3.0       # WP_RADIUS
    turn_radius_m: float = 0.9     # TURN_RADIUS
    turn_max_g: float = 0.6        # ATC_TURN_MAX_G
    steer_rate_deg_s: float = 120.0  # ATC_STR_RAT_MAX
    skid_steer: bool = False       # pivots on the spot past WP_PIVOT_ANGLE


def _braking_half_m(p: RoverTurnParams) -> float:
    v, a = p.wp_speed_m_s, p.accel_m_s2
    j = p.jerk_m_s3 if p.jerk_m_s3 > 0 else a
    if v >= a * a / j:
        tr, tc = a / j, v / a - a / j
        return j * tr ** 3 / 6 + (a * a / (2 * j)) * tc / 2 + a * (tc / 2) ** 2 / 2
    return v ** 1.5 / (6 * math.sqrt(j))


def corner_cut_m(turn_deg: float, p: RoverTurnParams = RoverTurnParams()) -> float:
    """How far inside the corner point the rover passes, at most, for a heading change ``turn_deg``."""
    theta = math.radians(min(abs(turn_deg), 180.0))
    r_wp = p.wp_radius_m if p.skid_steer else max(p.wp_radius_m, p.turn_radius_m)
    return min(2 * _braking_half_m(p) * math.sin(theta / 2), r_wp) + 0.25


def corner_out_m(turn_deg: float, p: RoverTurnParams = RoverTurnParams()) -> float:
    """How far beyond the two legs a car-like rover swings, at most (0.05 m for a skid-steered one)."""
    if p.skid_steer:
        return 0.05
    theta = math.radians(min(abs(turn_deg), 180.0))
    v = min(p.wp_speed_m_s, math.sqrt(p.turn_max_g * G * p.turn_radius_m / 2))
    r = max(p.turn_radius_m, v / math.radians(p.steer_rate_deg_s), v * v / (p.turn_max_g * G))
    k = 1 - math.cos(theta)
    return k * r + 0.35 * k * k + 0.05
