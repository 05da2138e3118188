"""Helpers shared by the bridge tests."""

from __future__ import annotations

import math

from autopilot_bridge.types import MissionItem


def make_items(n: int, *, lat0: float = -35.36, lon0: float = 149.16, mission_type: int = 0,
               home: bool = True, ap_exact: bool = True) -> list[MissionItem]:
    """``n`` items: a home placeholder then waypoints on a spiral, every 7th a camera item.

    With ``ap_exact`` every value is one ArduPilot's AP_Mission stores exactly (NAV_WAYPOINT
    keeps only an integer param1, altitudes in cm, DO items come back in frame 0 with
    x = y = z = 0), so a read-back can be compared with ``items_equal``. Without it, items
    carry what ArduPilot drops (param2 = 0.5, DO items in frame 2).
    """
    items = [MissionItem(seq=0, command=16, frame=0, x=lat0, y=lon0, z=584.0,
                         mission_type=mission_type)] if home else []
    for k in range(len(items), n):
        a = 0.05 * k
        if k % 7 == 0:
            items.append(MissionItem(seq=k, command=206, frame=0 if ap_exact else 2,
                                     param1=25.0, param3=1.0, mission_type=mission_type))
            continue
        items.append(MissionItem(
            seq=k, command=16, frame=3, param1=float(k % 5),
            param2=0.0 if ap_exact else 0.5 * (k % 3),
            x=round(lat0 + 1e-4 * k * math.cos(a), 7), y=round(lon0 + 1e-4 * k * math.sin(a), 7),
            z=30.0 + (k % 11) + 0.25, mission_type=mission_type))
    return items
