"""The operator dashboard (``GET /``, ``/dashboard``) and the map data it draws.

``GET /dashboard``     the self-contained HTML page (``gcs/api/static/dashboard.html``)
``GET /``              the same page for browsers (``Accept: text/html``), the JSON index otherwise
``GET /georef.json``   the :class:`~gcs.geo.georef.GeoReference` of ``mosaic.png`` pixels
``GET /overlay.json``  route, goal and vehicle positions already in mosaic pixels, plus a
                       change stamp per artifact (the page reloads an image when its stamp changes)

The georeference is the ``georef.json`` artifact if the daemon publishes one, else the
``georef.json`` file beside ``mosaic.png`` (where :func:`gcs.imagery.outputs` writes it).
"""

from __future__ import annotations

import asyncio
import json
import math
import pathlib
import zlib
from collections.abc import Mapping
from importlib import resources
from typing import Any

from gcs.geo.georef import GeoReference
from gcs.store import GcsState, VehicleStatus

__all__ = ["DASHBOARD_RESOURCE", "artifact_stamps", "dashboard_html", "load_georef", "overlay_pixels"]

#: Package resource of the page.
DASHBOARD_RESOURCE = ("gcs.api", "static/dashboard.html")


class GeorefMissing(LookupError):
    """No georeference for the mosaic yet (the message says why)."""


def dashboard_html() -> str:
    """The dashboard page text (read from the package data on each call: it is small)."""
    package, name = DASHBOARD_RESOURCE
    return resources.files(package).joinpath(name).read_text(encoding="utf-8")


def _read_artifact(value: pathlib.Path | bytes, what: str) -> bytes:
    if isinstance(value, bytes):
        return value
    try:
        return pathlib.Path(value).read_bytes()
    except OSError as exc:
        raise GeorefMissing(f"{what} at {value} cannot be read: {exc.strerror or exc}") from None


def load_georef(state: GcsState) -> GeoReference:
    """The georeference of the snapshot's ``mosaic.png`` (blocking file read).

    Raises
    ------
    GeorefMissing
        No mosaic yet, the mosaic is held as bytes without a ``georef.json`` artifact,
        or the file is absent.
    ValueError
        ``georef.json`` is not a valid GeoReference (the message names the file and field).
    """
    value = state.artifacts.get("georef.json")
    source = "georef.json artifact"
    if value is None:
        mosaic = state.artifacts.get("mosaic.png")
        if mosaic is None:
            raise GeorefMissing("mosaic.png has not been produced yet, so it has no georeference")
        if isinstance(mosaic, bytes):
            raise GeorefMissing("mosaic.png is held in memory without a georef.json artifact")
        value = pathlib.Path(mosaic).with_name("georef.json")
        source = str(value)
        if not value.is_file():
            raise GeorefMissing(f"no georef.json beside mosaic.png ({value})")
    text = _read_artifact(value, "georef.json")
    try:
        return GeoReference.loads(text.decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"{source}: {exc}") from None


def artifact_stamps(artifacts: Mapping[str, pathlib.Path | bytes]) -> dict[str, str | None]:
    """A short stamp per artifact that changes when its content changes.

    Paths: ``m<mtime_ns>-<size>`` (the daemon replaces files atomically); bytes:
    ``b<size>-<crc32>``; None for a path whose file is missing.
    """
    stamps: dict[str, str | None] = {}
    for name, value in artifacts.items():
        if isinstance(value, bytes):
            stamps[name] = f"b{len(value)}-{zlib.crc32(value):08x}"
            continue
        try:
            st = pathlib.Path(value).stat()
        except OSError:
            stamps[name] = None
            continue
        stamps[name] = f"m{st.st_mtime_ns}-{st.st_size}"
    return stamps


def _px(georef: GeoReference, lonlat: list[list[float]]) -> list[list[float]]:
    if not lonlat:
        return []
    lon = [float(p[0]) for p in lonlat]
    lat = [float(p[1]) for p in lonlat]
    cols, rows = georef.lonlat_to_pixel(lon, lat)
    return [[round(float(c), 2), round(float(r), 2)] for c, r in zip(cols, rows)
            if math.isfinite(float(c)) and math.isfinite(float(r))]


def _route_pixels(georef: GeoReference, route: dict[str, Any] | None) -> dict[str, Any]:
    out: dict[str, Any] = {"lines_px": [], "goal_px": None, "status": None, "length_m": None}
    if not route:
        return out
    for feature in route.get("features", []):
        geom = feature.get("geometry") or {}
        props = feature.get("properties") or {}
        coords = geom.get("coordinates") or []
        if geom.get("type") == "LineString":
            out["lines_px"].append(_px(georef, coords))
            out["status"] = props.get("status", out["status"])
            out["length_m"] = props.get("length_m", out["length_m"])
        elif geom.get("type") == "MultiLineString":
            out["lines_px"].extend(_px(georef, line) for line in coords)
        elif geom.get("type") == "Point" and props.get("kind") == "goal":
            pts = _px(georef, [coords])
            out["goal_px"] = pts[0] if pts else None
    return out


def _vehicle_pixels(georef: GeoReference, vehicles: Mapping[str, VehicleStatus]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    w, h = georef.width, georef.height
    for name, v in sorted(vehicles.items()):
        if v.lat_deg is None or v.lon_deg is None or (v.lat_deg == 0.0 and v.lon_deg == 0.0):
            continue
        pts = _px(georef, [[v.lon_deg, v.lat_deg]])
        if not pts:
            continue
        x, y = pts[0]
        inside = (w <= 0 or 0 <= x <= w - 1) and (h <= 0 or 0 <= y <= h - 1)
        out[name] = {"kind": v.kind, "x_px": x, "y_px": y, "yaw_deg": v.yaw_deg, "on_map": inside}
    return out


#: Stretch states drawn on the map (``roads.geojson`` features with ``kind == "stretch"``).
STRETCH_STATES = ("passable", "blocked", "unknown")


def _stretch_pixels(georef: GeoReference, roads: dict[str, Any] | None) -> dict[str, list[list[list[float]]]]:
    out: dict[str, list[list[list[float]]]] = {k: [] for k in STRETCH_STATES}
    for feature in (roads or {}).get("features", []):
        props = feature.get("properties") or {}
        geom = feature.get("geometry") or {}
        if props.get("kind") != "stretch" or geom.get("type") != "LineString":
            continue
        state = props.get("state")
        if state in out:
            line = _px(georef, geom.get("coordinates") or [])
            if len(line) >= 2:
                out[state].append(line)
    return out


def overlay_pixels(georef: GeoReference, vehicles: Mapping[str, VehicleStatus],
                   route_geojson: dict[str, Any] | None, roads_geojson: dict[str, Any] | None = None
                   ) -> dict[str, Any]:
    """Route, goal and vehicle positions in mosaic pixel coordinates ``(col, row)``.

    Parameters
    ----------
    georef : GeoReference
        Of the mosaic raster.
    vehicles : mapping of str to VehicleStatus
        Vehicles without a position (or at 0, 0: no GPS fix) are left out.
    route_geojson : dict or None
        ``route.geojson`` content (lon, lat): LineString route, Point goal.
    roads_geojson : dict or None
        ``roads.geojson`` content: its prior-road stretches (``kind: "stretch"``) by ``state``.

    Returns
    -------
    dict
        ``{"width", "height", "gsd_m", "route": {"lines_px", "goal_px", "status", "length_m"},
        "vehicles": {name: {"kind", "x_px", "y_px", "yaw_deg", "on_map"}},
        "stretches": {"passable" | "blocked" | "unknown": [line_px, ...]}}``.
    """
    gsd = georef.gsd_m
    return {
        "width": georef.width,
        "height": georef.height,
        "gsd_m": gsd if math.isfinite(gsd) else None,
        "route": _route_pixels(georef, route_geojson),
        "vehicles": _vehicle_pixels(georef, vehicles),
        "stretches": _stretch_pixels(georef, roads_geojson),
    }


def _load_geojson(state: GcsState, name: str) -> dict[str, Any] | None:
    value = state.artifacts.get(name)
    if value is None:
        return None
    try:
        data = json.loads(_read_artifact(value, name))
    except (GeorefMissing, ValueError):
        return None  # being replaced or bad: the layer stays empty this time
    return data if isinstance(data, dict) else None


def overlay_document(state: GcsState) -> dict[str, Any]:
    """The ``GET /overlay.json`` body for a snapshot (blocking file reads: run in a thread).

    ``georef`` is null and ``reason`` says why when there is no mosaic georeference yet;
    ``stamps`` is always filled.
    """
    doc: dict[str, Any] = {"version": state.version, "stamps": artifact_stamps(state.artifacts),
                           "georef": None, "reason": None}
    try:
        georef = load_georef(state)
    except (GeorefMissing, ValueError) as exc:
        doc["reason"] = str(exc)
        return doc
    doc["georef"] = georef.to_dict()
    doc.update(overlay_pixels(georef, state.vehicles, _load_geojson(state, "route.geojson"),
                              _load_geojson(state, "roads.geojson")))
    # a fleet's other rovers: route_<name>.geojson each
    doc["routes"] = {name[len("route_"):-len(".geojson")]: _route_pixels(georef, _load_geojson(state, name))
                     for name in sorted(state.artifacts) if name.startswith("route_") and name.endswith(".geojson")}
    return doc


async def overlay_document_async(state: GcsState) -> dict[str, Any]:
    """:func:`overlay_document` in a worker thread."""
    return await asyncio.to_thread(overlay_document, state)
