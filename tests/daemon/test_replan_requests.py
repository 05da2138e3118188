"""Which road stretches a flight replan looks at again and which it goes round."""

from __future__ import annotations

import numpy as np

from gcs.daemon import Daemon
from gcs.daemon.types import RoadSnapshot
from gcs.settings import Settings

A, B, C = (149.1601, -35.3601), (149.1602, -35.3602), (149.1603, -35.3603)


def _snapshot(frames: int) -> RoadSnapshot:
    # A and B: unknown (A a canopy lane that frames saw, B one no frame showed: no imagery there); C: blocked
    return RoadSnapshot(np.zeros((4, 4), bool), None, frames, unknown_lonlat=(A, B), blocked_lonlat=(C,))


def test_an_unknown_stretch_is_looked_at_revisit_max_times_then_gone_round(tmp_path) -> None:
    d = Daemon(Settings(out_dir=tmp_path, copter_url="tcp:127.0.0.1:1", rover_url=None, revisit_max=2))
    start = (149.16, -35.36)
    requests = []
    for frames in (10, 20, 30):  # three maps, each ending before the goal
        d.survey.request_flight_replan(start, _snapshot(frames))
        requests.append(d.survey.requests.get_nowait())
        d.survey.count_looks(requests[-1][2], [A, B], 15.0)  # each flight passes over A and B
    (_, _, revisit1, avoid1, again1), (_, _, revisit2, avoid2, _), (_, _, revisit3, avoid3, again3) = requests
    assert set(revisit1) == set(revisit2) == {A, B} and avoid1 == avoid2 == (C,)
    # looked at twice and still unknown, seen or not: the next corridor runs round them (and the
    # blocked one); kept, a never-seen B would be neither looked at again nor gone round, and the
    # replan would find nothing left to fly while the corridor's path still ran over it
    assert revisit3 == () and set(avoid3) == {C, A, B}
    # ... to be looked at again (revisit_max_cut_off, default 4) should going round them cut the rover off
    assert again1 == () and set(again3) == {A, B}
    assert any("going round 2 still unknown after 2 looks" in n for n in d.store.snapshot.notes)
    d.survey.request_flight_replan(start, _snapshot(30))  # the same map again: no second replan for it
    assert d.survey.requests.empty()


def test_a_stretch_no_flight_went_over_is_not_counted_as_looked_at(tmp_path) -> None:
    """A replan's corridor may leave an unknown stretch out: it keeps its looks for a later flight
    (it is neither dropped from the revisits nor gone round as if it had been seen twice)."""
    d = Daemon(Settings(out_dir=tmp_path, copter_url="tcp:127.0.0.1:1", rover_url=None, revisit_max=2))
    start = (149.16, -35.36)
    far = [(149.1700, -35.3700), (149.1710, -35.3700)]  # a flight line 1 km from A and B
    for frames in (10, 20, 30):
        d.survey.request_flight_replan(start, _snapshot(frames))
        _, _, revisit, avoid, _ = d.survey.requests.get_nowait()
        assert set(revisit) == {A, B} and avoid == (C,)
        assert d.survey.count_looks(revisit, far, 15.0) == 0
    # then a flight line through A, 9 m beside B: with a 5 m cover radius it looks at A only
    assert d.survey.count_looks((A, B), [(149.1601, -35.3601), (149.1601, -35.3605)], 5.0) == 1
    assert d.survey.revisits == {(round(A[0], 5), round(A[1], 5)): 1}


def test_a_replan_planned_for_a_stretch_counts_its_look(tmp_path) -> None:
    """The flight a replan plans for stretches on its corridor counts a look at each of them, and not
    at a stretch off the corridor: planned with the daemon's own stages over a street grid."""
    from gcs.daemon.stages import DefaultStages
    from gcs.daemon.survey import look_radius_m
    from gcs.geo.crs import LocalFrame
    from gcs.survey.mission import survey_waypoints
    from tests.daemon.test_daemon_pipeline import ORIGIN_LONLAT, _prior_roads

    frame = LocalFrame.around(*ORIGIN_LONLAT)
    to_ll = _prior_roads(tmp_path / "prior.geojson", frame)
    settings = Settings(out_dir=tmp_path / "out", prior_roads=tmp_path / "prior.geojson", survey_alt_m=60.0,
                        copter_url="tcp:127.0.0.1:1", rover_url=None)
    stages = DefaultStages(settings)
    mapped = (to_ll(-100, -100), to_ll(500, -100), to_ll(500, 500), to_ll(-100, 500))  # all of it imaged
    targets = (to_ll(200, 60), to_ll(200, 150), to_ll(0, 310))  # two on the corridor's street, one far off it
    job = stages.plan_survey(to_ll(200, 0), to_ll(400, 400), home_lonlat=to_ll(400, 0), home_alt_msl_m=584.0,
                             mapped_lonlat=mapped, revisit_lonlat=targets)
    assert job.items
    d = Daemon(settings)
    looked = d.survey.count_looks(targets, survey_waypoints(job.items), look_radius_m(job))
    assert looked == 2, (survey_waypoints(job.items), targets)
    assert set(d.survey.revisits) == {(round(ll[0], 5), round(ll[1], 5)) for ll in targets[:2]}


def test_each_flight_replan_is_written_to_replans_json(tmp_path) -> None:
    """What a replan was asked to look at and go round, and what it planned, is kept for review."""
    import json

    from gcs.daemon.types import SurveyJob

    d = Daemon(Settings(out_dir=tmp_path, copter_url="tcp:127.0.0.1:1", rover_url=None))
    d.survey.log_replan((149.16, -35.36), (A, B), (C,), SurveyJob(items=(), summary={"connected": False}))
    d.survey.log_replan((149.17, -35.37), (A,), (), SurveyJob(items=(), summary={"path_length_m": 325.0}))
    doc = json.loads((tmp_path / "replans.json").read_text())
    first, second = doc["replans"]
    assert first["look_at_lonlat"] == [list(A), list(B)] and first["go_round_lonlat"] == [list(C)]
    assert first["plan"] == {"connected": False} and first["items"] == 0
    assert second["start_lonlat"] == [149.17, -35.37] and second["plan"]["path_length_m"] == 325.0


def test_nothing_left_says_why() -> None:
    from gcs.daemon.survey import _why_nothing_left
    from gcs.daemon.types import SurveyJob

    cut = _why_nothing_left(SurveyJob(items=(), summary={"connected": False, "path_length_m": None}), [A, B, C])
    assert "no road of the prior network joins the rover to the goal round the 3 stretches" in cut
    mapped = _why_nothing_left(SurveyJob(items=(), summary={"connected": True, "path_length_m": 325.4}), [])
    assert "shortest way round, 325 m, is mapped already" in mapped
    assert _why_nothing_left(SurveyJob(items=()), []) == ""


def test_stretches_looked_at_revisit_max_cut_off_times_are_not_looked_at_again(tmp_path) -> None:
    d = Daemon(Settings(out_dir=tmp_path, copter_url="tcp:127.0.0.1:1", rover_url=None, revisit_max=2,
                        revisit_max_cut_off=3))
    for _ in range(3):
        d.survey.count_looks((A,), [A, B], 15.0)
    d.survey.count_looks((B,), [A, B], 15.0)
    d.survey.count_looks((B,), [A, B], 15.0)
    d.survey.request_flight_replan((149.16, -35.36), _snapshot(10))
    _, _, revisit, avoid, again = d.survey.requests.get_nowait()
    assert revisit == () and set(avoid) == {A, B, C} and again == (B,)  # A had its 3 looks


def test_a_rover_cut_off_by_stretches_gone_round_looks_at_them_again(tmp_path) -> None:
    """Going round two stretches still unknown after their looks cuts the rover's street off: the
    replan flies over them once more instead of finding nothing left (planned with the real stages
    over a street grid, all of it mapped already)."""
    from gcs.daemon.stages import DefaultStages
    from gcs.geo.crs import LocalFrame
    from gcs.survey.mission import survey_waypoints
    from tests.daemon.test_daemon_pipeline import ORIGIN_LONLAT, _prior_roads

    frame = LocalFrame.around(*ORIGIN_LONLAT)
    to_ll = _prior_roads(tmp_path / "prior.geojson", frame)
    settings = Settings(out_dir=tmp_path / "out", prior_roads=tmp_path / "prior.geojson", survey_alt_m=60.0,
                        copter_url="tcp:127.0.0.1:1", rover_url=None, rover_goal_lonlat=to_ll(400, 300))
    d = Daemon(settings, stages=DefaultStages(settings))
    mapped = (to_ll(-100, -100), to_ll(500, -100), to_ll(500, 500), to_ll(-100, 500))
    rover, x1, x2 = to_ll(0, 100), to_ll(0, 40), to_ll(0, 160)  # the rover between the two on its street
    home = to_ll(400, 0)
    job, _, _, told = d.survey.plan(rover, home, 584.0, mapped, (), (x1, x2), ())
    assert not job.items and job.summary["connected"] is False and told is None
    job, revisit, blocked, told = d.survey.plan(rover, home, 584.0, mapped, (), (x1, x2), (x1, x2))
    assert job.items and job.summary["connected"] is True
    assert set(revisit) == {x1, x2} and blocked == () and "looking again at 2 of them" in told
    assert d.survey.count_looks(revisit, survey_waypoints(job.items), 27.0) == 2  # the flight passes over both


def test_a_rover_cut_off_is_told_which_doubtful_stretch_would_open_its_way(tmp_path) -> None:
    """Nothing left to fly and the rover cut off: the note and replans.json name the stretch still
    unknown after every look that the way round the blocked one runs over, and how an operator who
    can see it is passable says so (planned with the real stages over a street grid)."""
    import json

    from gcs.daemon.stages import DefaultStages
    from gcs.daemon.survey import _deciding_note
    from gcs.daemon.types import SurveyJob
    from gcs.geo.crs import LocalFrame
    from tests.daemon.test_daemon_pipeline import ORIGIN_LONLAT, _prior_roads

    frame = LocalFrame.around(*ORIGIN_LONLAT)
    to_ll = _prior_roads(tmp_path / "prior.geojson", frame)
    goal = to_ll(400, 300)
    settings = Settings(out_dir=tmp_path / "out", prior_roads=tmp_path / "prior.geojson", survey_alt_m=60.0,
                        copter_url="tcp:127.0.0.1:1", rover_url=None, rover_goal_lonlat=goal)
    d = Daemon(settings, stages=DefaultStages(settings))
    rover, south, north = to_ll(0, 100), to_ll(0, 40), to_ll(0, 160)  # blocked south of it, doubtful north
    d.survey.request_flight_replan(rover, RoadSnapshot(np.zeros((4, 4), bool), None, 10, blocked_lonlat=(south,)))
    deciding = d.survey.deciding(rover, goal, (south, north))
    found, ids = deciding
    assert found.lonlat == (north,) and ids == (None,)  # no road map yet: no stretch id to give
    assert abs(found.length_m - 600.0) < 6.0  # north 100 m, east 400 m, north 100 m on the grid
    assert d.survey.deciding(rover, goal, (south,))[0].lonlat == ()  # only the blocked one gone round: nothing to decide
    (tmp_path / "out").mkdir()
    d.survey.log_replan(rover, (), (south, north), SurveyJob(items=(), summary={"connected": False}), deciding)
    entry = json.loads((tmp_path / "out" / "replans.json").read_text())["replans"][-1]
    assert entry["deciding"]["stretch_ids"] == [None] and entry["deciding"]["length_m"] == found.length_m
    assert entry["deciding"]["lonlat"] == [[round(north[0], 7), round(north[1], 7)]]
    note = _deciding_note((found, (156,)))
    assert "runs over 1 stretch still unknown after every look: stretch 156 at" in note
    assert "POST /stretches/156?state=passable" in note and f"({found.length_m:.0f} m on the prior network)" in note
    assert "even over those still unknown" in _deciding_note((type(found)(), ()))
    many = type(found)(tuple((149.16 + k * 1e-4, -35.36) for k in range(8)), 700.0)
    assert "runs over 8 stretches" in _deciding_note((many, tuple(range(8)))) and "and 3 more (replans.json)" in \
        _deciding_note((many, tuple(range(8))))
