"""The fleet in the settings: several copters and rovers, each with its own link, and a rover each its goal.

``gcs.json``::

    {"copters": [{"link": "tcp:127.0.0.1:5760", "images_dir": "run/img1"},
                 {"link": "tcp:127.0.0.1:5780", "images_dir": "run/img2", "alt_m": 70}],
     "rovers": [{"link": "tcp:127.0.0.1:5770", "goal": [149.170, -35.360]},
                {"link": "udpin:0.0.0.0:14551", "sysid": 4, "goal": {"lat_deg": -35.36, "lon_deg": 149.168}}]}

Several vehicles may share one link (a radio or ``mavlink-router`` with several ``SYSID_THISMAV``): give
each its ``sysid``. The first copter and the first rover are also the settings' ``copter_url`` /
``images_dir`` and ``rover_url`` / ``rover_goal_lonlat`` / ``rover_start_lonlat`` (the one-vehicle
keys): with no ``copters`` / ``rovers`` list, those keys are the fleet.

Names: ``copter``, ``copter2``, ... and ``rover``, ``rover2``, ... unless given. The first copter flies
mission ``survey`` and the first rover ``rover_route`` (as with one of each); the others
``survey_<name>`` and ``rover_route_<name>``. A copter without an ``alt_m`` flies ``ALT_STEP_M`` above
the one before it (the first at ``survey_alt_m``): no two share an altitude band. A copter without an
``images_dir`` uses the settings' ``images_dir`` when it is the only one, else ``images_dir/<name>``.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["ALT_STEP_M", "CopterSpec", "RoverSpec", "image_sources", "mission_name", "parse_copters", "parse_rovers"]

#: Altitude between the survey heights of two copters: one band each (issue 22: no two copters in one
#: band within 30 m of each other).
ALT_STEP_M = 10.0


class FleetError(ValueError):
    """A copter or rover entry is invalid: ``(field, message)`` (the settings name the file)."""

    def __init__(self, field: str, message: str):
        self.field, self.message = field, message
        super().__init__(f"{field}: {message}")


@dataclasses.dataclass(frozen=True)
class CopterSpec:
    """One survey copter.

    Attributes
    ----------
    link : str
        Its connection string (``tcp:HOST:PORT``, ``udpin:HOST:PORT`` ...).
    name : str
    sysid : int or None
        Its SYSID_THISMAV when the link carries several vehicles.
    images_dir : pathlib.Path or None
        The folder its camera's geotagged images arrive in.
    alt_m : float or None
        Its survey height above its home (None until :func:`parse_copters` fills it in).
    """

    link: str
    name: str = "copter"
    sysid: int | None = None
    images_dir: pathlib.Path | None = None
    alt_m: float | None = None

    @property
    def mission(self) -> str:
        """The name of its survey mission."""
        return mission_name("survey", self.name, "copter")


@dataclasses.dataclass(frozen=True)
class RoverSpec:
    """One ground vehicle and its goal.

    Attributes
    ----------
    link : str
    goal_lonlat : (lon, lat)
    start_lonlat : (lon, lat) or None
        Where it starts if it reports no position yet.
    name : str
    sysid : int or None
    """

    link: str
    goal_lonlat: tuple[float, float]
    start_lonlat: tuple[float, float] | None = None
    name: str = "rover"
    sysid: int | None = None

    @property
    def mission(self) -> str:
        """The name of its route mission."""
        return mission_name("rover_route", self.name, "rover")


def image_sources(settings: Any) -> dict[str, pathlib.Path]:
    """Every copter's images folder by its frames' name prefix: "" for the first copter (or the
    ``images_dir`` of a daemon without copters), ``"<name>/"`` for the others (a
    :class:`gcs.settings.Settings`)."""
    out = {}
    for i, c in enumerate(settings.copter_specs):
        if c.images_dir is not None:
            out["" if i == 0 else f"{c.name}/"] = c.images_dir
    if not out and settings.images_dir is not None:
        out[""] = settings.images_dir
    return out


def mission_name(base: str, name: str, first: str) -> str:
    """``base`` for the first vehicle of its kind (named ``first``), ``base_<name>`` for the others."""
    return base if name == first else f"{base}_{name}"


def _lonlat(field: str, value: Any) -> tuple[float, float]:
    """``[lon, lat]`` or ``{"lat_deg", "lon_deg"}`` (world.json's form) -> (lon, lat)."""
    if isinstance(value, Mapping) and "lat_deg" in value and "lon_deg" in value:
        value = (value["lon_deg"], value["lat_deg"])
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)):
        raise FleetError(field, f"expected [lon, lat] or {{lat_deg, lon_deg}}, got {value!r}")
    lon, lat = float(value[0]), float(value[1])
    if not (-180 <= lon <= 180 and -90 <= lat <= 90):
        raise FleetError(field, f"(lon, lat) out of range: {value!r}")
    return lon, lat


def _entry(field: str, entry: Any, known: set[str]) -> dict[str, Any]:
    if isinstance(entry, (CopterSpec, RoverSpec)):
        entry = {k: v for k, v in dataclasses.asdict(entry).items() if v is not None}
        entry["goal"] = entry.pop("goal_lonlat", None)
        entry["start"] = entry.pop("start_lonlat", None)
        entry = {k: v for k, v in entry.items() if v is not None}
    if not isinstance(entry, Mapping):
        raise FleetError(field, f"expected an object, got {entry!r}")
    unknown = sorted(set(entry) - known)
    if unknown:
        raise FleetError(f"{field}.{unknown[0]}", f"unknown key (known: {', '.join(sorted(known))})")
    link = entry.get("link")
    if not isinstance(link, str) or not link:
        raise FleetError(f"{field}.link", f"expected a connection string, got {link!r}")
    sysid = entry.get("sysid")
    if sysid is not None and (isinstance(sysid, bool) or not isinstance(sysid, int) or not 1 <= sysid <= 255):
        raise FleetError(f"{field}.sysid", f"must be 1..255 or null, got {sysid!r}")
    name = entry.get("name")
    if name is not None and (not isinstance(name, str) or not name.isidentifier()):
        raise FleetError(f"{field}.name", f"expected a name of letters, digits and _, got {name!r}")
    return dict(entry)


def _names(entries: Sequence[dict[str, Any]], first: str, field: str) -> list[str]:
    names = [e.get("name") or (first if i == 0 else f"{first}{i + 1}") for i, e in enumerate(entries)]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise FleetError(f"{field}[{i}].name", f"{n!r} is used twice")
    return names


def _same_vehicle_twice(specs: Sequence[CopterSpec | RoverSpec], field: str) -> None:
    """Vehicles of one kind sharing a link are told apart by sysid: each needs its own."""
    for i, s in enumerate(specs):
        for j, o in enumerate(specs[:i]):
            if o.link == s.link and (s.sysid is None or o.sysid is None or s.sysid == o.sysid):
                raise FleetError(f"{field}[{i}]", f"shares link {s.link} with {field}[{j}]: vehicles sharing a "
                                                  "link need each its own 'sysid'")


def parse_copters(entries: Sequence[Any], *, base_alt_m: float, images_dir: pathlib.Path | None,
                  base_dir: pathlib.Path | None = None) -> tuple[CopterSpec, ...]:
    """Copter entries (dicts from JSON or :class:`CopterSpec`) -> complete specs.

    Raises
    ------
    FleetError
        A bad entry (names the entry and key).
    """
    raw = [_entry(f"copters[{i}]", e, {"link", "name", "sysid", "images_dir", "alt_m"})
           for i, e in enumerate(entries)]
    names = _names(raw, "copter", "copters")
    out: list[CopterSpec] = []
    for i, (e, name) in enumerate(zip(raw, names)):
        alt = e.get("alt_m")
        if alt is None:
            alt = base_alt_m + ALT_STEP_M * i
        if isinstance(alt, bool) or not isinstance(alt, (int, float)) or not math.isfinite(alt) or alt <= 0:
            raise FleetError(f"copters[{i}].alt_m", f"must be a height > 0, got {alt!r}")
        folder = e.get("images_dir")
        if folder is not None:
            if not isinstance(folder, (str, pathlib.PurePath)) or not str(folder):
                raise FleetError(f"copters[{i}].images_dir", f"expected a path, got {folder!r}")
            folder = pathlib.Path(folder)
            if base_dir is not None and not folder.is_absolute():
                folder = base_dir / folder
        elif images_dir is not None:
            folder = images_dir if len(raw) == 1 else images_dir / name
        out.append(CopterSpec(link=e["link"], name=name, sysid=e.get("sysid"), images_dir=folder, alt_m=float(alt)))
    _same_vehicle_twice(out, "copters")
    alts = [c.alt_m for c in out]
    for i, a in enumerate(alts):
        if any(abs(a - b) < ALT_STEP_M for b in alts[:i]):
            raise FleetError(f"copters[{i}].alt_m", f"{a:g} m is within {ALT_STEP_M:g} m of another copter's "
                                                    "altitude: each copter needs its own altitude band")
    return tuple(out)


def parse_rovers(entries: Sequence[Any]) -> tuple[RoverSpec, ...]:
    """Rover entries (dicts from JSON, with ``goal`` and optional ``start``, or :class:`RoverSpec`) -> specs.

    Raises
    ------
    FleetError
    """
    raw = [_entry(f"rovers[{i}]", e, {"link", "name", "sysid", "goal", "start"}) for i, e in enumerate(entries)]
    names = _names(raw, "rover", "rovers")
    out = []
    for i, (e, name) in enumerate(zip(raw, names)):
        if e.get("goal") is None:
            raise FleetError(f"rovers[{i}].goal", "every rover needs its goal ([lon, lat])")
        goal = _lonlat(f"rovers[{i}].goal", e["goal"])
        start = None if e.get("start") is None else _lonlat(f"rovers[{i}].start", e["start"])
        out.append(RoverSpec(link=e["link"], goal_lonlat=goal, start_lonlat=start, name=name, sysid=e.get("sysid")))
    _same_vehicle_twice(out, "rovers")
    return tuple(out)
