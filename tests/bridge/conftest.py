"""Helpers shared by the bridge tests."""

from __future__ import annotations

import math

from autopilot_bridge.types import MissionItem


def make_items(n: int, *, lat0: float = -35.36, lon0: float = 149.16, mission_type: int = 0,
               home: bool = True) -> list[MissionItem]:
    """``n`` items: a home placeholder then waypoints on a spiral with varied params."""
    items = [MissionItem(seq=0, command=16, frame=0, x=lat0, y=lon0, z=584.0,
                         mission_type=mission_type)] if home else []
    for k in range(len(items), n):
        a = 0.05 * k
        items.append(MissionItem(
            seq=k, command=16 if k % 7 else 206, frame=3 if k % 7 else 2,
            param1=float(k % 5) if k % 7 else 25.0, param2=0.5 * (k % 3),
            x=(lat0 + 1e-4 * k * math.cos(a)) if k % 7 else 0.0,
            y=(lon0 + 1e-4 * k * math.sin(a)) if k % 7 else 0.0,
            z=30.0 + (k % 11) if k % 7 else 0.0, mission_type=mission_type))
    return items
