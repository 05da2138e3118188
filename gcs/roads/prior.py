"""The prior road network as lon/lat polylines with widths, for the road detector.

Both ``gcs mosaic --prior-roads`` and the live daemon read the prior network
through :func:`load_prior_lines`, so their road maps are built from the same
evidence.
"""

from __future__ import annotations

import json
import pathlib
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["load_prior_lines", "prior_lines_from_geojson", "DEFAULT_WIDTH_M"]

#: Road width assumed where the source does not say (OSM ``width`` is rarely set).
DEFAULT_WIDTH_M = 6.0


def prior_lines_from_geojson(doc: dict[str, Any], *, source: str = "<geojson>"
                             ) -> list[tuple[npt.NDArray[np.float64], float]]:
    """LineStrings / MultiLineStrings of a GeoJSON FeatureCollection as ``(lonlat (N, 2), width_m)``.

    Raises
    ------
    ValueError
        A feature that is not a line, naming the feature.
    """
    lines: list[tuple[npt.NDArray[np.float64], float]] = []
    for i, f in enumerate(doc.get("features", [])):
        g = f.get("geometry") or {}
        width = float((f.get("properties") or {}).get("width_m", DEFAULT_WIDTH_M))
        if g.get("type") == "LineString":
            lines.append((np.asarray(g["coordinates"], float)[:, :2], width))
        elif g.get("type") == "MultiLineString":
            lines.extend((np.asarray(c, float)[:, :2], width) for c in g["coordinates"])
        elif g:
            raise ValueError(f"{source}: feature {i}: expected LineString, got {g.get('type')}")
    return lines


def load_prior_lines(path: str | pathlib.Path) -> list[tuple[npt.NDArray[np.float64], float]]:
    """Read a prior road network file (GeoJSON, ``.osm``, ``.osm.bz2``, ``.osm.pbf``) as polylines."""
    path = pathlib.Path(path)
    if path.suffix.lower() in (".geojson", ".json"):
        return prior_lines_from_geojson(json.loads(path.read_text(encoding="utf-8")), source=str(path))
    from gcs.survey.roadnet import load_road_network

    net = load_road_network(path)
    return [(np.asarray(line, float), DEFAULT_WIDTH_M) for line in net.polylines_lonlat()]
