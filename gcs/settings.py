"""Daemon settings: one frozen dataclass, loadable from JSON with errors that name the field.

Example ``gcs.json``::

    {"copter_url": "tcp:127.0.0.1:5760", "rover_url": "tcp:127.0.0.1:5770",
     "images_dir": "run/images", "out_dir": "run/out", "prior_roads": "world/prior_roads.geojson",
     "rover_goal_lonlat": [149.170, -35.360], "survey_alt_m": 60, "api_port": 8080}
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import types
import typing
from collections.abc import Mapping
from typing import Any

from gcs.fleet import CopterSpec, FleetError, RoverSpec, parse_copters, parse_rovers

__all__ = ["Settings", "SettingsError", "load_settings"]


class SettingsError(ValueError):
    """A setting is missing or invalid.

    Parameters
    ----------
    field : str
        The setting's name.
    message : str
        What is wrong.
    source : str
        The file (or "<settings>").
    """

    def __init__(self, field: str, message: str, source: str = "<settings>"):
        self.field = field
        self.message = message
        self.source = source
        super().__init__(f"{source}: setting {field!r}: {message}")


@dataclasses.dataclass(frozen=True)
class Settings:
    """Everything the daemon needs (paths, links, survey and pipeline knobs).

    Attributes
    ----------
    copter_url, rover_url : str or None
        Connection strings (``tcp:HOST:PORT``, ``udpin:HOST:PORT`` ...); None = no such vehicle.
    out_dir : pathlib.Path
        Where mosaic/roads/route outputs and exported missions are written.
    images_dir : pathlib.Path or None
        Folder watched for new geotagged JPEGs.
    prior_roads : pathlib.Path or None
        Prior road network (GeoJSON / OSM) the survey is planned over.
    rover_goal_lonlat : (lon, lat) or None
        Where the rover must go.
    operating_area_lonlat : [[lon, lat], ...] or None
        The area of operations (a polygon): rover routes stay inside it (less the rover's half-width),
        as inside a fence; a goal outside it is unreachable. None: anywhere on the map. ``gcs demo``
        sets it to its world's picture, the only ground its camera can see.
    rover_start_lonlat : (lon, lat) or None
        Rover start if it has no position yet (else its reported position is used).
    survey_alt_m, survey_speed_m_s : float
        Survey flight height above home and ground speed.
    camera : str
        Survey camera name (``gcs.survey.camera.camera_by_name``; "sitl" = the simulator's).
    overlap, sidelap : float
        Front / side image overlap as fractions (0.6 = 60 %).
    max_side_px : int or None
        Downscale incoming images to this longer side before mosaicking (None: the
        pipeline's default, the same as ``gcs mosaic``'s).
    route_planner : str
        "rrt" | "astar" | "thesis-rrt" (``gcs.routing.frontier``).
    route_snap_m : float
        Rover start / goal farther than this from a mapped road cannot be routed.
    rover_width_m : float
        The rover's width: its route keeps half of it from the edge of the passable road.
    rover_speed_m_s : float
        The rover's speed between items (its WP_SPEED): how far it cuts and swings round an item.
    rover_stuck_s : float
        A rover armed in AUTO on its route that stands this long (turning less than 5 deg) more than
        3.5 m from its next item is stuck against something the map did not show: it backs out
        along its own track (DO_SET_REVERSE), the place it touched is closed on the map, and the
        route is planned again (``gcs.routing.stuck``). 0: not watched.
    route_corner_margin_m : float
        Items are placed so that every leg keeps this much more from the road's edge: room for
        the rover to round an item inside the corner (ArduPilot cuts corners; docs/routing.md).
    route_start_slack_m : float
        A rover beside a piece of mapped road that leads nowhere starts its route on a road that
        does, if that road is at most this much farther away (``RouteParams.start_slack_px``).
    fly_survey, drive_rover : bool
        Upload *and start* the missions (False: upload only, the operator starts them).
    api_host, api_port : str, int
        Status API (port 0 = any free port). Loopback by default.
    api_cors_origins : tuple of str
        Browser origins allowed to call the API (none: no CORS headers).
    signing_key_file : pathlib.Path or None
        MAVLink2 signing key for both vehicle links (64 hex digits or a passphrase, mode
        0600; see docs/security.md). None: links are not signed.
    poll_interval_s : float
        Images folder polling period.
    telemetry_interval_s : float
        How often vehicle status is published.
    outputs_every_frames : int
        Rewrite mosaic/roads outputs (and replan the route) after this many new frames.
    outputs_min_interval_s : float
        ... but not more often than this (and this long after the last frame when frames stop).
    outputs_files_interval_s : float
        Between those updates only the road snapshot for routing is taken; the files (a full
        re-render) are written at most this often, and once frames stop arriving.
    replan_min_interval_s : float
        Minimum time between two route replans.
    connect_timeout_s, retry_delay_s : float
        Vehicle link: wait for the first HEARTBEAT; delay before reconnecting.
    arm_timeout_s : float
        How long a vehicle start waits for the autopilot to accept arming and the mode changes
        (its EKF takes tens of seconds after a boot); then the start fails with its reason.
    flight_replans_max : int or None
        How many times the aircraft may be sent out again from the rover when the goal is not
        reachable on the map (battery, airspace); None: no limit.
    revisit_max : int
        Flight replans may send the aircraft back to a road stretch whose passability is still
        unknown at most this many times; then the next replan goes round it.
    revisit_max_cut_off : int
        ... unless going round all of those leaves the rover no road to the goal: the replan then
        looks at them again, up to this many looks each, before it says nothing is left to survey.
    seed : int
        Randomness of the planners (``np.random.default_rng(seed)``).
    plan_workers : int
        Worker processes rover routes are planned in (0: in the daemon's own threads, where the
        whole-raster planning holds frame processing and the event loop back).
    adjust_workers : int
        1: the mosaic's global adjustment solves in a worker process (0: in a thread of the daemon,
        where it competes with the frames for the interpreter lock).
    copters, rovers : tuple of CopterSpec / RoverSpec
        The fleet (:mod:`gcs.fleet`): several copters sharing the survey, several rovers each to its own
        goal. Given as JSON lists of ``{"link", ...}`` objects. The first of each is also ``copter_url``
        and ``rover_url`` / ``rover_goal_lonlat`` / ``rover_start_lonlat`` (the list wins over those keys);
        empty: those keys are the fleet (:attr:`copter_specs`, :attr:`rover_specs`).
    """

    out_dir: pathlib.Path = pathlib.Path("gcs_out")
    copter_url: str | None = "tcp:127.0.0.1:5760"
    rover_url: str | None = "tcp:127.0.0.1:5770"
    gcs_sysid: int = 255
    gcs_compid: int = 190
    images_dir: pathlib.Path | None = None
    prior_roads: pathlib.Path | None = None
    rover_goal_lonlat: tuple[float, float] | None = None
    rover_start_lonlat: tuple[float, float] | None = None
    operating_area_lonlat: tuple[tuple[float, float], ...] | None = None
    survey_alt_m: float = 60.0
    survey_speed_m_s: float = 8.0
    camera: str = "sitl"
    overlap: float = 0.6
    sidelap: float = 0.3
    max_side_px: int | None = None
    route_planner: str = "rrt"
    route_snap_m: float = 30.0
    route_start_slack_m: float = 3.0
    rover_width_m: float = 1.0
    rover_speed_m_s: float = 2.0
    rover_stuck_s: float = 5.0
    route_corner_margin_m: float = 0.5
    fly_survey: bool = True
    drive_rover: bool = True
    api_host: str = "127.0.0.1"
    api_port: int = 8080
    api_cors_origins: tuple[str, ...] = ()
    signing_key_file: pathlib.Path | None = None
    poll_interval_s: float = 0.5
    telemetry_interval_s: float = 0.5
    outputs_every_frames: int = 5
    outputs_min_interval_s: float = 5.0
    outputs_files_interval_s: float = 30.0
    replan_min_interval_s: float = 5.0
    connect_timeout_s: float = 15.0
    retry_delay_s: float = 2.0
    arm_timeout_s: float = 120.0
    flight_replans_max: int | None = None
    revisit_max: int = 2
    revisit_max_cut_off: int = 4
    seed: int = 0
    plan_workers: int = 1
    adjust_workers: int = 1
    copters: tuple[CopterSpec, ...] = ()
    rovers: tuple[RoverSpec, ...] = ()

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.name in ("copters", "rovers"):
                continue
            value = getattr(self, f.name)
            object.__setattr__(self, f.name, _coerce(f.name, value, _hints()[f.name]))
        self._fleet()
        self._validate()

    def _fleet(self) -> None:
        """Parse the ``copters`` / ``rovers`` lists; their first entries become the one-vehicle keys."""
        for name in ("copters", "rovers"):
            if not isinstance(getattr(self, name), (list, tuple)):
                raise SettingsError(name, f"expected a list of {{link, ...}} objects, got {getattr(self, name)!r}")
        try:
            copters = parse_copters(self.copters, base_alt_m=self.survey_alt_m, images_dir=self.images_dir)
            rovers = parse_rovers(self.rovers)
        except FleetError as exc:
            raise SettingsError(exc.field, exc.message) from None
        object.__setattr__(self, "copters", copters)
        object.__setattr__(self, "rovers", rovers)
        if copters:
            object.__setattr__(self, "copter_url", copters[0].link)
        if rovers:
            object.__setattr__(self, "rover_url", rovers[0].link)
            object.__setattr__(self, "rover_goal_lonlat", rovers[0].goal_lonlat)
            object.__setattr__(self, "rover_start_lonlat", rovers[0].start_lonlat or self.rover_start_lonlat)

    @property
    def copter_specs(self) -> tuple[CopterSpec, ...]:
        """Every copter: the ``copters`` list, else the one ``copter_url`` names (none without it)."""
        if self.copters:
            return self.copters
        if not self.copter_url:
            return ()
        return (CopterSpec(link=self.copter_url, images_dir=self.images_dir, alt_m=self.survey_alt_m),)

    @property
    def rover_specs(self) -> tuple[RoverSpec, ...]:
        """Every rover with a goal: the ``rovers`` list, else the one ``rover_url`` and ``rover_goal_lonlat``
        name (none without a goal; a rover link without a goal is only watched)."""
        if self.rovers:
            return self.rovers
        if not self.rover_url or self.rover_goal_lonlat is None:
            return ()
        return (RoverSpec(link=self.rover_url, goal_lonlat=self.rover_goal_lonlat,
                          start_lonlat=self.rover_start_lonlat),)

    def _validate(self) -> None:
        for name in ("overlap", "sidelap"):
            if not 0 <= getattr(self, name) < 1:
                raise SettingsError(name, f"must be a fraction in [0, 1), got {getattr(self, name)}")
        if self.max_side_px is not None and self.max_side_px < 16:
            raise SettingsError("max_side_px", f"must be >= 16 or null, got {self.max_side_px}")
        if self.route_planner not in ("rrt", "astar", "thesis-rrt"):
            raise SettingsError("route_planner", f"expected rrt, astar or thesis-rrt, got {self.route_planner!r}")
        positive = ("outputs_min_interval_s", "route_snap_m", "rover_speed_m_s", "survey_alt_m", "survey_speed_m_s", "poll_interval_s",
                    "telemetry_interval_s", "connect_timeout_s", "arm_timeout_s")
        for name in positive:
            if not getattr(self, name) > 0:
                raise SettingsError(name, f"must be > 0, got {getattr(self, name)}")
        for name in ("replan_min_interval_s", "retry_delay_s", "route_start_slack_m", "rover_width_m",
                     "route_corner_margin_m", "rover_stuck_s"):
            if getattr(self, name) < 0:
                raise SettingsError(name, f"must be >= 0, got {getattr(self, name)}")
        if self.flight_replans_max is not None and self.flight_replans_max < 0:
            raise SettingsError("flight_replans_max", f"must be >= 0 or null, got {self.flight_replans_max}")
        if self.plan_workers < 0:
            raise SettingsError("plan_workers", f"must be >= 0, got {self.plan_workers}")
        if self.adjust_workers not in (0, 1):
            raise SettingsError("adjust_workers", f"must be 0 or 1, got {self.adjust_workers}")
        if self.outputs_every_frames < 1:
            raise SettingsError("outputs_every_frames", f"must be >= 1, got {self.outputs_every_frames}")
        if not 0 <= self.api_port <= 65535:
            raise SettingsError("api_port", f"must be 0..65535, got {self.api_port}")
        for name in ("gcs_sysid", "gcs_compid"):
            if not 1 <= getattr(self, name) <= 255:
                raise SettingsError(name, f"must be 1..255, got {getattr(self, name)}")
        for name in ("rover_goal_lonlat", "rover_start_lonlat"):
            ll = getattr(self, name)
            if ll is not None and not (-180 <= ll[0] <= 180 and -90 <= ll[1] <= 90):
                raise SettingsError(name, f"expected (lon, lat) in degrees, got {ll}")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, source: str = "<settings>",
                     base_dir: pathlib.Path | None = None) -> Settings:
        """Build from a dict (e.g. parsed JSON); relative paths are taken from ``base_dir``.

        Raises
        ------
        SettingsError
            Unknown key or invalid value (names the key and the source).
        """
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise SettingsError(unknown[0], f"unknown setting (known: {', '.join(sorted(names))})", source)
        values = dict(data)
        if base_dir is not None:
            for key in ("out_dir", "images_dir", "prior_roads", "signing_key_file"):
                if isinstance(values.get(key), str) and not os.path.isabs(values[key]):
                    values[key] = str(base_dir / values[key])
            if isinstance(values.get("copters"), list):
                values["copters"] = [
                    {**c, "images_dir": str(base_dir / c["images_dir"])}
                    if isinstance(c, dict) and isinstance(c.get("images_dir"), str)
                    and not os.path.isabs(c["images_dir"]) else c for c in values["copters"]]
        try:
            return cls(**values)
        except SettingsError as exc:
            raise SettingsError(exc.field, exc.message, source) from None

    @classmethod
    def for_world(cls, world_dir: str | os.PathLike[str], **overrides: Any) -> Settings:
        """Settings for a ``python -m sitl world`` folder (INTERFACES.md §4).

        ``rover_start_lonlat`` / ``rover_goal_lonlat`` come from ``world.json`` and
        ``prior_roads`` is its ``prior_roads.geojson``; ``overrides`` win.

        Raises
        ------
        SettingsError
            No readable ``world.json`` or a missing / invalid start or goal.
        """
        wdir = pathlib.Path(world_dir)
        source = str(wdir / "world.json")
        try:
            meta = json.loads((wdir / "world.json").read_text(encoding="utf-8"))
        except OSError as exc:
            raise SettingsError("world", f"cannot read: {exc.strerror or exc}", source) from None
        except json.JSONDecodeError as exc:
            raise SettingsError("world", f"invalid JSON at line {exc.lineno}: {exc.msg}", source) from None
        values: dict[str, Any] = {}
        for key, name in (("rover_start", "rover_start_lonlat"), ("rover_goal", "rover_goal_lonlat")):
            pt = meta.get(key)
            if not isinstance(pt, dict) or "lat_deg" not in pt or "lon_deg" not in pt:
                raise SettingsError(name, f"world.json has no '{key}': {{lat_deg, lon_deg}}", source)
            values[name] = (pt["lon_deg"], pt["lat_deg"])
        prior = wdir / "prior_roads.geojson"
        if prior.is_file():
            values["prior_roads"] = prior
        area = _picture_outline(meta)
        if area is not None:
            values["operating_area_lonlat"] = area
        values.update(overrides)
        return cls.from_mapping(values, source=source)

    def replace(self, **changes: Any) -> Settings:
        """A copy with some settings changed (validated)."""
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict (paths as strings, tuples as lists)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("copters", "rovers"):
                out[f.name] = [_spec_dict(spec) for spec in v]
                continue
            out[f.name] = str(v) if isinstance(v, pathlib.Path) else list(v) if isinstance(v, tuple) else v
        return out


def _spec_dict(spec: CopterSpec | RoverSpec) -> dict[str, Any]:
    """A fleet entry as JSON (the keys :mod:`gcs.fleet` reads back)."""
    d = dataclasses.asdict(spec)
    if isinstance(spec, RoverSpec):
        d["goal"], d["start"] = list(d.pop("goal_lonlat")), d.pop("start_lonlat")
        d["start"] = None if d["start"] is None else list(d["start"])
    return {k: (str(v) if isinstance(v, pathlib.Path) else v) for k, v in d.items() if v is not None}


_HINTS: dict[str, Any] | None = None


def _hints() -> dict[str, Any]:
    global _HINTS
    if _HINTS is None:
        _HINTS = typing.get_type_hints(Settings)
    return _HINTS


def _coerce(name: str, value: Any, hint: Any) -> Any:
    args = typing.get_args(hint)
    optional = type(None) in args
    if value is None:
        if optional:
            return None
        raise SettingsError(name, "must not be null")
    base = hint
    if optional or isinstance(hint, types.UnionType):
        base = next(a for a in args if a is not type(None))
    if base is pathlib.Path:
        if not isinstance(value, (str, os.PathLike)) or not str(value):
            raise SettingsError(name, f"expected a path, got {value!r}")
        return pathlib.Path(value)
    if base is bool:
        if not isinstance(value, bool):
            raise SettingsError(name, f"expected true/false, got {value!r}")
        return value
    if base is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SettingsError(name, f"expected an integer, got {value!r}")
        return value
    if base is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise SettingsError(name, f"expected a finite number, got {value!r}")
        return float(value)
    if base is str:
        if not isinstance(value, str) or not value:
            raise SettingsError(name, f"expected a non-empty string, got {value!r}")
        return value
    if typing.get_origin(base) is tuple and typing.get_args(base)[-1] is Ellipsis and typing.get_args(base)[0] is not str:
        # a polygon: [[lon, lat], ...], at least three corners
        pts = [_coerce(f"{name}[{i}]", v, typing.get_args(base)[0]) for i, v in enumerate(value)] \
            if isinstance(value, (list, tuple)) else None
        if pts is None or len(pts) < 3:
            raise SettingsError(name, f"expected a polygon [[lon, lat], ...] of at least 3 corners, got {value!r}")
        return tuple(pts)
    if typing.get_origin(base) is tuple and typing.get_args(base)[-1] is Ellipsis:
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v for v in value):
            raise SettingsError(name, f"expected a list of non-empty strings, got {value!r}")
        return tuple(value)
    if typing.get_origin(base) is tuple:
        if (not isinstance(value, (list, tuple)) or len(value) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise SettingsError(name, f"expected [lon, lat], got {value!r}")
        return (float(value[0]), float(value[1]))
    return value


#: ``for_world``: the operating area is the world's picture grown by this margin (m). A world's road
#: may bend out past its picture's edge for a few metres, the camera seeing its inner half: world
#: 9400 (1400x1000 m) has the one way to a rover's goal run 0.7 m past the edge for 20 m, where the
#: truth's shortest way drives along the road's inner half; a fence inside the picture cut it, and
#: the rover stood at a frontier for good. Beyond this pad the fence holds as before (sweep world
#: 8203's rover had been sent 6 m past the picture, onto road no frame could ever show).
PICTURE_MARGIN_M = -2.0


def _picture_outline(meta: dict[str, Any]) -> list[list[float]] | None:
    """The outline (lon, lat) of a world's picture (``ortho_px_to_crs``, ``size_px``) moved ``PICTURE_MARGIN_M``
    inwards (outwards when negative); None where world.json does not say."""
    import numpy as np

    try:
        m = np.asarray(meta["ortho_px_to_crs"], float)
        w, h = (float(v) for v in meta["size_px"])
        epsg = int(meta["epsg"])
        gsd = float(meta["gsd_m"])
    except (KeyError, TypeError, ValueError):
        return None
    from gcs.geo.crs import transformer

    k = PICTURE_MARGIN_M / gsd
    cols = np.array([k, w - k, w - k, k]) - 0.5
    rows = np.array([k, k, h - k, h - k]) - 0.5
    e = m[0, 0] * cols + m[0, 1] * rows + m[0, 2]
    n = m[1, 0] * cols + m[1, 1] * rows + m[1, 2]
    lon, lat = transformer(epsg, 4326).transform(e, n)
    return [[float(a), float(b)] for a, b in zip(lon, lat)]


def load_settings(path: str | os.PathLike[str], **overrides: Any) -> Settings:
    """Read settings from a JSON file (relative paths are relative to the file).

    Raises
    ------
    SettingsError
        Unreadable file, invalid JSON (with line), unknown key or invalid value.
    """
    p = pathlib.Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise SettingsError("file", f"cannot read: {exc.strerror or exc}", str(p)) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SettingsError("json", f"invalid JSON at line {exc.lineno}: {exc.msg}", str(p)) from None
    if not isinstance(data, dict):
        raise SettingsError("json", "expected a JSON object", str(p))
    data.update(overrides)
    return Settings.from_mapping(data, source=str(p), base_dir=p.parent)
