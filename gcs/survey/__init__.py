"""Survey planning over a prior road network (thesis §4.1): camera model, corridor, traveling-wave TSP, missions.

Public API::

    from gcs.survey import (load_road_network, survey_geometry, camera_by_name,
                            plan_survey, SurveyParams, replan_survey)
    net = load_road_network("roads.osm.pbf")
    geo = survey_geometry(camera_by_name("sitl"), alt_m=60, overlap=0.5, sidelap=0.3, speed_m_s=8)
    plan = plan_survey(net, net.to_xy(lon0, lat0), net.to_xy(lon1, lat1), geo, params=SurveyParams())
    items = plan.mission_items()          # autopilot_bridge.types.MissionItem list, seq 0 = home
    fleet = make_fleet([home1_lonlat, home2_lonlat], camera_by_name("sitl"), base_alt_m=60)
    shares = split_survey(net, start_xy, goal_xy, fleet)   # one SurveyPlan per copter (gcs.survey.fleet)
"""

from gcs.survey.camera import (
    CAMERAS,
    Camera,
    CameraGeometry,
    camera_by_name,
    custom_camera,
    survey_geometry,
)
from gcs.survey.corridor import Corridor, CorridorParams, build_corridor, prune_covered
from gcs.survey.fleet import Aircraft, FleetParams, assign_replan, fleet_altitudes, make_fleet, split_survey
from gcs.survey.mission import build_mission
from gcs.survey.planner import SurveyParams, SurveyPlan, plan_from_corridor, plan_survey
from gcs.survey.replan import ReplanParams, replan_survey
from gcs.survey.roadnet import RoadNetwork, RoadNetworkError, RoadParams, load_road_network
from gcs.survey.tsp import TspParams, closed_tour, open_tour
from gcs.survey.wave import plan_lawnmower, plan_wave

__all__ = [
    "CAMERAS",
    "Aircraft",
    "Camera",
    "CameraGeometry",
    "Corridor",
    "CorridorParams",
    "FleetParams",
    "ReplanParams",
    "RoadNetwork",
    "RoadNetworkError",
    "RoadParams",
    "SurveyParams",
    "SurveyPlan",
    "TspParams",
    "assign_replan",
    "build_corridor",
    "build_mission",
    "camera_by_name",
    "closed_tour",
    "custom_camera",
    "fleet_altitudes",
    "load_road_network",
    "make_fleet",
    "open_tour",
    "plan_from_corridor",
    "plan_lawnmower",
    "plan_survey",
    "plan_wave",
    "prune_covered",
    "replan_survey",
    "split_survey",
    "survey_geometry",
]
