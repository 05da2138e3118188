"""Rover routing on a boolean road raster: RRT, grid optimum, smoothing, incomplete maps, push.

Pure cores (no I/O, randomness through an injected ``rng``):

* :mod:`gcs.routing.grid` - road raster utilities (clearance, components, snapping);
* :mod:`gcs.routing.collision` - exact segment-on-road checks (pixel supercover);
* :mod:`gcs.routing.rrt` - the thesis' modified RRT (§4.2.1), made reliable at scale;
* :mod:`gcs.routing.astar` - optimal reference on the 8-connected grid + any-angle pulling;
* :mod:`gcs.routing.smooth` - shortcut smoothing and waypoint thinning that stay on road;
* :mod:`gcs.routing.frontier` - incomplete maps, intermediate goals, replanning (§4.2.2);
* :mod:`gcs.routing.result` - :class:`PlanResult`;
* :mod:`gcs.routing.maps` - seeded generators of test/bench road rasters;
* :mod:`gcs.routing.traffic` - several rovers on one map: conflict zones, reservations, hold points
  (geometry in :mod:`gcs.routing.traffic_geom`).

Edge: :mod:`gcs.routing.push` converts pixel paths to lat/lon and drives a rover.
"""

from gcs.routing.frontier import Replanner, RouteParams, plan_route
from gcs.routing.result import PlanResult, PlanStatus

__all__ = ["PlanResult", "PlanStatus", "Replanner", "RouteParams", "plan_route"]
