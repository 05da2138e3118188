"""Link-fault scenarios over a whole mission (the tests are in ``test_link_faults.py``;
``bench/faults.py`` runs them for its table): the real ``gcs run`` against ``python -m sitl`` copter and rover
subprocesses, driving the rover to the goal while the links misbehave.

* 30 % loss with 5 % duplication and 5 % reordering on both vehicle links (every port), at
  speedup 10 and at speedup 1 (ArduPilot's own pace);
* a 20 s cut of the copter link mid-survey through a TCP relay (connections dropped and refused);
* the rover rebooted while it drives (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN with the force magic, from
  a second GCS on its SERIAL1);
* a second GCS (sysid 250) on the rover: an upload started and left stalled across the daemon's
  route uploads (DENIED), then a mission of its own completed while the rover drives.

Each run must end with the rover within :data:`GOAL_M` of the world's goal (as ``gcs demo``
judges it), every upload verified, the vehicles holding the journal's missions, and no image lost.

Worlds (:data:`WORLDS`): generated with no blockage, so that the rover can reach the goal on the
first survey's map and what is tested is the link fault, not the road map. 300x200 m seeds 1..3
were flown clean at speedup 10: seed 1 ends on the map frontier 15 m short of the goal (a mapping
limit, not a link one), seeds 2 and 3 reach it in 45-60 s; seed 3's route (200-230 m, driven from
the middle of the survey) leaves time for a reboot or a foreign mission mid-drive. At speedup 1
the world is 160x120 m (seed 1, a 70 m route): the rover reaches the goal in about 2 min with
30 % loss (200x150 m took 3 min). Survey flights and drives stay seeded (sitl ``--seed``), but
the daemon's timing is load-dependent; each check holds whichever way a race goes.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import math
import pathlib
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from tests.helpers.relay import TcpRelay
from tests.helpers.second_gcs import SecondGcs
from tests.reliability.harness import (
    GcsRun,
    Vehicles,
    gcs_args,
    image_names,
    journal_frames,
    journal_notes,
    vehicles,
)

#: The rover is at the goal within this distance (``gcs demo``'s test).
GOAL_M = 6.0
#: name -> (size_m, seed): generated with no blockage (see the module docstring).
WORLDS = {"fast": ((300.0, 200.0), 3), "slow": ((160.0, 120.0), 1)}
#: The loss scenario's link faults (sitl ``--loss --dup --reorder``), on every port of both vehicles.
LOSS = ("--loss", "0.3", "--dup", "0.05", "--reorder", "0.05")
CUT_S = 20.0
#: The stalled second GCS lets go this long after the last road map was routed on.
RELEASE_AFTER_S = 8.0


@dataclasses.dataclass
class Ctx:
    """A running scenario: what the steps act on, what they saw and when (``time.time()``)."""

    v: Vehicles
    run: GcsRun
    goal: tuple[float, float]
    out: pathlib.Path
    relay: TcpRelay | None = None
    status: dict[str, Any] = dataclasses.field(default_factory=dict)
    marks: dict[str, float] = dataclasses.field(default_factory=dict)
    seen: dict[str, Any] = dataclasses.field(default_factory=dict)
    threads: list[threading.Thread] = dataclasses.field(default_factory=list)
    errors: list[str] = dataclasses.field(default_factory=list)

    def rover(self) -> dict[str, Any]:
        return self.status.get("vehicles", {}).get("rover") or {}

    def goal_m(self) -> float | None:
        """The rover's distance to the goal (m), None before its first position."""
        pos = self.rover().get("position") or {}
        if pos.get("lat_deg") is None:
            return None
        kx = math.cos(math.radians(pos["lat_deg"]))
        return math.hypot((pos["lon_deg"] - self.goal[0]) * kx * 111_320.0, (pos["lat_deg"] - self.goal[1]) * 111_320.0)

    def background(self, what: str, fn: Callable[[], Any]) -> None:
        """Run ``fn`` in a thread (the poll loop goes on watching /status); failures are kept."""
        def body() -> None:
            try:
                self.seen[what] = fn()
            except Exception as exc:  # noqa: BLE001 - reported by the test
                self.errors.append(f"{what}: {type(exc).__name__}: {exc}")
        t = threading.Thread(target=body, name=what, daemon=True)
        t.start()
        self.threads.append(t)


#: A step: (what, condition on the context, action). Steps fire once each, in order.
Step = tuple[str, Callable[[Ctx], bool], Callable[[Ctx], None]]


def make_link_world(tmp: pathlib.Path, name: str) -> tuple[pathlib.Path, dict[str, Any]]:
    from sitl.world import generate_world

    size, seed = WORLDS[name]
    w = tmp / "world"
    return w, generate_world(w, seed=seed, size_m=size, gsd_m=0.2, blockages=0)


def fly_to_goal(tmp: pathlib.Path, world: str, *, speedup: float = 10.0, faults: Sequence[str] = (),
                relay: bool = False, steps: Sequence[Step] = (), watch: Callable[[Ctx], None] | None = None,
                wait_survey: bool = True, timeout_s: float = 200.0, gcs_extra: Sequence[str] = ()) -> dict[str, Any]:
    """Run the mission with the steps' faults; return what happened (see :func:`_results`).

    AssertionError if the rover does not reach the goal (and, with ``wait_survey``, the survey
    flight does not finish) in ``timeout_s``.
    """
    wpath, meta = make_link_world(tmp, world)
    goal = (meta["rover_goal"]["lon_deg"], meta["rover_goal"]["lat_deg"])
    out = tmp / "out"
    t0 = time.monotonic()
    with vehicles(tmp, wpath, meta, speedup=speedup, copter_extra=faults, rover_extra=faults) as v, \
            contextlib.ExitStack() as stack:
        rel = stack.enter_context(TcpRelay(v.copter.port)) if relay else None
        run = GcsRun(gcs_args(wpath, v, out, copter_url=rel.url if rel else None, extra=gcs_extra),
                     log=tmp / "gcs.log")
        ctx = Ctx(v, run, goal, out, rel)
        try:
            run.wait_url()
            _poll(ctx, list(steps), watch, wait_survey, t0 + timeout_s)
            ctx.marks["end"] = time.time()
            settled = _wait_images_journaled(ctx, out)
            lost = missions_lost(v, out)  # while the daemon runs: an upload in flight ends first
        finally:
            for t in ctx.threads:
                t.join(30)
            code = run.stop()
        assert code == 0, run.tail()
    return _results(ctx, out, settled, lost, time.monotonic() - t0)


def _poll(ctx: Ctx, steps: list[Step], watch: Callable[[Ctx], None] | None, wait_survey: bool,
          deadline: float) -> None:
    """Poll /status: fire the steps in order; return once they fired and the rover is at the goal."""
    import httpx

    while True:
        if ctx.run.proc.poll() is not None:
            raise AssertionError(f"gcs run exited ({ctx.run.proc.returncode}):\n{ctx.run.tail()}")
        with contextlib.suppress(httpx.HTTPError):
            ctx.status = ctx.run.status()
        if ctx.status:
            if watch is not None:
                watch(ctx)
            if steps and steps[0][1](ctx):
                what, _, act = steps.pop(0)
                ctx.marks[what] = time.time()
                act(ctx)
            d = ctx.goal_m()
            p = ctx.status["pipeline"]
            survey_over = p["survey_status"] in ("done", "complete") or not wait_survey
            if not steps and d is not None and d < GOAL_M and survey_over and not any(t.is_alive() for t in ctx.threads):
                return
        if time.monotonic() > deadline:
            left = ", ".join(s[0] for s in steps) or "none"
            raise AssertionError(f"timeout: rover {ctx.goal_m()} m from the goal, steps left: {left}, pipeline "
                                 f"{json.dumps(ctx.status.get('pipeline'))}, errors {ctx.errors}, marks {ctx.marks}\n"
                                 f"rover {json.dumps(ctx.rover())}\nnotes:\n" + "\n".join(ctx.status.get("notes", ()))
                                 + f"\n{ctx.run.tail()}")
        time.sleep(0.2)


def _wait_images_journaled(ctx: Ctx, out: pathlib.Path, timeout_s: float = 60.0) -> list[str]:
    """The images on disk now; waits until the journal holds each of them (or ``timeout_s``)."""
    names = image_names(ctx.v.images)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not set(names) <= {n for n, _ in journal_frames(out)}:
        time.sleep(0.5)
    return names


def vehicle_missions(v: Vehicles) -> dict[str, list[Any]]:
    """Each vehicle's mission, downloaded on its SERIAL1 by another GCS (sysid 251)."""
    from autopilot_bridge import connect

    async def one(url: str, sysid: int) -> list[Any]:
        async with await connect(url, sysid=251, compid=190, connect_timeout_s=10.0) as link:
            vehicle = await link.wait_vehicle(sysid, timeout=15.0)
            for attempt in range(3):
                try:
                    return await vehicle.download_mission()
                except Exception:
                    if attempt == 2:
                        raise
            return []

    return {"copter": asyncio.run(one(v.copter.url_serial1, 1)), "rover": asyncio.run(one(v.rover.url_serial1, 2))}


def _journal_missions(out: pathlib.Path) -> dict[str, Any]:
    """The journal's missions (read-only: the daemon may be writing)."""
    import sqlite3

    from gcs.journal import MissionRow, items_from_json

    con = sqlite3.connect(f"file:{out / 'state.sqlite'}?mode=ro", uri=True)
    try:
        return {name: MissionRow(name, items_from_json(items), vt, None, bool(up)) for name, items, vt, up in
                con.execute("SELECT name, items, vehicle_type, uploaded FROM missions")}
    finally:
        con.close()


def _items_lost(held: Sequence[Any], ours: Sequence[Any]) -> int:
    """Items of our mission (home excluded) the vehicle does not hold as uploaded."""
    from gcs.daemon.resume import same_items

    return sum(not (i < len(held) and same_items(held[:1] + [held[i]], [ours[0], ours[i]]))
               for i in range(1, len(ours))) + max(0, len(held) - len(ours))


def _note_times(out: pathlib.Path) -> list[tuple[float, str]]:
    import sqlite3

    con = sqlite3.connect(f"file:{out / 'state.sqlite'}?mode=ro", uri=True)
    try:
        return list(con.execute("SELECT t, text FROM notes ORDER BY id"))
    finally:
        con.close()


def missions_lost(v: Vehicles, out: pathlib.Path, tries: int = 5) -> dict[str, int | None]:
    """Per vehicle, the items of the journal's last verified mission it does not hold (None: no
    mission journaled). Read back again after 2 s while they differ: the daemon may be uploading."""
    lost: dict[str, int | None] = {}
    for attempt in range(tries):
        if attempt:
            time.sleep(2.0)
        held, rows = vehicle_missions(v), _journal_missions(out)
        lost = {role: _items_lost(held[role], rows[name].items) if name in rows else None
                for role, name in (("copter", "survey"), ("rover", "rover_route"))}
        if not any(lost.values()):
            break
    return lost


def _results(ctx: Ctx, out: pathlib.Path, settled: list[str], lost: dict[str, int | None],
             wall_s: float) -> dict[str, Any]:
    rows = _journal_missions(out)
    names = [n for n, _ in journal_frames(out)]
    images_lost = len(set(settled) - set(names)) + len(names) - len(set(names))
    return {"out": out, "notes": journal_notes(out), "note_times": _note_times(out), "marks": ctx.marks,
            "seen": ctx.seen, "errors": ctx.errors, "final": ctx.status, "goal_m": ctx.goal_m(),
            "missions": {k: (r.uploaded, len(r.items)) for k, r in rows.items()}, "items_lost": lost,
            "images_lost": images_lost, "wall_s": wall_s, "relay": ctx.relay.stats if ctx.relay else None}


def first_note_after(res: dict[str, Any], t: float, pred: Callable[[str], bool]) -> float | None:
    """Seconds from ``t`` (``time.time()``) to the first journal note after it that ``pred`` accepts."""
    for tn, text in res["note_times"]:
        if tn >= t and pred(text):
            return tn - t
    return None


def check_mission(res: dict[str, Any]) -> None:
    """What every scenario must end with: rover at the goal, uploads verified, missions held, no image lost."""
    notes = res["notes"]
    assert res["errors"] == [], res["errors"]
    assert res["goal_m"] is not None and res["goal_m"] < GOAL_M, res["goal_m"]
    assert any(n.startswith("survey uploaded") for n in notes), notes
    assert any(n.startswith("rover route uploaded") for n in notes), notes
    assert res["missions"]["survey"][0] and res["missions"]["rover_route"][0], res["missions"]
    # the vehicles hold the journal's (verified) missions at the end: nothing left half-uploaded
    assert res["items_lost"] == {"copter": 0, "rover": 0}, res["items_lost"]
    assert not [n for n in notes if "could not be verified" in n or n.startswith("survey failed")], notes
    assert res["images_lost"] == 0, res["images_lost"]
    assert res["final"]["pipeline"]["survey_status"] != "failed", res["final"]["pipeline"]


# -- scenarios (also run by bench/faults.py) ----------------------------------------------------------

def run_loss(tmp: pathlib.Path, *, speedup: float, seed: int = 7) -> dict[str, Any]:
    """30 % loss + 5 % duplication + 5 % reordering on both links, the whole mission."""
    slow = speedup < 5
    return fly_to_goal(tmp, "slow" if slow else "fast", speedup=speedup, faults=(*LOSS, "--seed", str(seed)),
                       wait_survey=not slow, timeout_s=300.0 if slow else 200.0)


def _pipeline(c: Ctx) -> dict[str, Any]:
    return c.status["pipeline"]


def _rover_driving(c: Ctx) -> bool:
    """The rover drives in AUTO (what it does, not the daemon's route_status, which shows the
    planner's verdict while a replan runs)."""
    r = c.rover()
    return (bool(r.get("armed")) and r.get("mode") == "AUTO"
            and ((r.get("position") or {}).get("groundspeed_m_s") or 0.0) > 0.5)


def _at_goal_stopped(c: Ctx) -> bool:
    """At the goal and stopped: a replan gives a route under MIN_ROUTE_M, nothing is pushed."""
    d = c.goal_m()
    return d is not None and d < 2.0 and ((c.rover().get("position") or {}).get("groundspeed_m_s") or 0.0) < 0.2


def _noted_since(c: Ctx, mark: str, text: str) -> bool:
    """A journal note containing ``text`` written after the step ``mark`` fired."""
    return any(t >= c.marks[mark] and text in n for t, n in _note_times(c.out))


def _link_up(c: Ctx, role: str) -> bool:
    return bool(((c.status["vehicles"].get(role) or {}).get("link") or {}).get("connected"))


def run_cut(tmp: pathlib.Path, *, seconds: float = CUT_S, mode: str = "drop") -> dict[str, Any]:
    """The copter link (through a TCP relay) cut for ``seconds`` mid-survey, then restored."""
    def watch(c: Ctx) -> None:
        if c.relay is not None and c.relay.cutting and not _link_up(c, "copter"):
            c.seen.setdefault("copter_link_lost", time.time())
        seq = ((c.status["vehicles"].get("copter") or {}).get("mission") or {}).get("seq") or 0
        if "cut" not in c.marks:
            c.seen["seq_at_cut"], c.seen["images_at_cut"] = seq, _pipeline(c)["images_ingested"]
        elif "copter link back" in c.marks:
            c.seen["seq_after"] = max(seq, c.seen.get("seq_after", 0))

    steps: list[Step] = [
        ("cut", lambda c: _pipeline(c)["survey_status"] == "flying" and _pipeline(c)["images_ingested"] >= 3,
         lambda c: c.relay.cut(seconds, mode=mode)),  # type: ignore[union-attr]
        ("restored", lambda c: not c.relay.cutting, lambda c: None),  # type: ignore[union-attr]
        ("copter link back", lambda c: _link_up(c, "copter"), lambda c: None),
    ]
    return fly_to_goal(tmp, "fast", relay=True, steps=steps, watch=watch)


def run_reboot(tmp: pathlib.Path) -> dict[str, Any]:
    """The rover rebooted (forced, while armed) from a second GCS on its SERIAL1 while it drives."""
    def reboot(c: Ctx) -> None:
        def go() -> int:
            with SecondGcs(c.v.rover.url_serial1, target_system=2) as other:
                return other.reboot(force=True)
        c.background("reboot_ack", go)

    def watch(c: Ctx) -> None:
        r = c.rover()
        if "start_goal_m" not in c.seen and c.goal_m() is not None:
            c.seen["start_goal_m"] = c.goal_m()
        if "reboot" in c.marks and not r.get("armed"):
            c.seen.setdefault("rover_disarmed", time.time())
            c.seen.setdefault("goal_m_at_reboot", c.goal_m())
        if "rover_disarmed" in c.seen and (d := c.goal_m()) is not None:
            c.seen["max_goal_m_after_reboot"] = max(d, c.seen.get("max_goal_m_after_reboot", 0.0))
        if "rover_disarmed" in c.seen and r.get("armed") and r.get("mode") == "AUTO":
            c.seen.setdefault("rover_driving_again", time.time())
        if any("rover rebooted" in n for n in c.status.get("notes", ())):
            c.seen["told_in_status"] = True

    def driving_midway(c: Ctx) -> bool:
        d, d0 = c.goal_m(), c.seen.get("start_goal_m")
        return _rover_driving(c) and d is not None and d0 is not None and d0 - 20.0 > d > 50.0

    steps: list[Step] = [("reboot", driving_midway, reboot),
                         ("rover driving again", lambda c: "rover_driving_again" in c.seen, lambda c: None)]
    return fly_to_goal(tmp, "fast", steps=steps, watch=watch, wait_survey=False)


def run_second_gcs(tmp: pathlib.Path) -> dict[str, Any]:
    """A second GCS (sysid 250) on the rover's SERIAL1.

    First it starts an upload and leaves it stalled (restarted whenever the rover times it out)
    from the moment the rover's link is up (before the daemon's first route plan) until :data:`RELEASE_AFTER_S` after the last road map was
    routed on (longer than the daemon's three tries of one upload): every route upload the daemon
    tries meanwhile is DENIED, and no new map will ask for a route again. Then it completes a
    mission of its own (another item count, every waypoint where the rover is: it ends that
    mission at once and stands still in AUTO) twice: while the rover drives the route the daemon finally uploaded (the daemon's count check
    or its next route push may put its route back first), and once the rover stopped at the goal
    (nothing is pushed there: the count check must notice it).
    """
    release = threading.Event()

    def stall(c: Ctx) -> None:
        def go() -> Any:
            with SecondGcs(c.v.rover.url_serial1, target_system=2) as other:
                return other.stall_upload(300.0, stop=release)
        c.background("stall", go)

    def map_final(c: Ctx) -> bool:  # no new road map is coming: nothing asks for a route any more
        p = _pipeline(c)
        placed = p["frames_registered"] + p["frames_geotag"]
        return (p["survey_status"] in ("done", "complete") and p["images_pending"] == 0 and p["map_frames"] == placed
                and p["route_frames"] == placed and p["route_status"] not in ("planning", "waiting"))

    def other_mission(what: str) -> Callable[[Ctx], None]:
        def act(c: Ctx) -> None:
            ours = int((c.rover().get("mission") or {}).get("total") or 0)
            pos = c.rover()["position"]
            here = (pos["lat_deg"], pos["lon_deg"])
            # stop here: the rover soon ends this mission and stands still in AUTO; not our item count
            points = [here] * (ours + 2)

            def go() -> int:
                with SecondGcs(c.v.rover.url_serial1, target_system=2) as other:
                    return other.upload(points)
            c.background(f"{what}_ack", go)
        return act

    def driving(c: Ctx) -> bool:
        d = c.goal_m()
        return _rover_driving(c) and d is not None and d > 60.0

    # the stall takes the rover's mission protocol as soon as its link is up, before the daemon's first
    # route plan: a fast map could otherwise have the route up (and the rover at the goal) first
    steps: list[Step] = [("stall", lambda c: _link_up(c, "rover"), stall),
                         ("map final", map_final, lambda c: None),
                         ("release", lambda c: time.time() > c.marks["map final"] + RELEASE_AFTER_S,
                          lambda c: release.set()),
                         # while it drives; or, should the rover have got there first (its route went up
                         # before the stall took the protocol), once it stopped at the goal
                         ("other mission", lambda c: driving(c) or ("release" in c.marks and _at_goal_stopped(c)),
                          other_mission("other")),
                         ("other mission at the goal", lambda c: "other_ack" in c.seen and _at_goal_stopped(c),
                          other_mission("at_goal")),
                         ("route back at the goal", lambda c: "at_goal_ack" in c.seen and _noted_since(
                             c, "other mission at the goal", "rover mission restored"), lambda c: None)]
    return fly_to_goal(tmp, "fast", steps=steps, wait_survey=False)


def _told(res: dict[str, Any], text: str) -> bool:
    return any(text in n for n in res["notes"])


def _after(res: dict[str, Any], mark: str, text: str) -> float | None:
    return first_note_after(res, res["marks"][mark], lambda n: text in n)


def _link_loss_pct(res: dict[str, Any], role: str) -> float:
    return float(((res["final"]["vehicles"].get(role) or {}).get("link") or {}).get("link_loss_pct") or 0.0)


def check_loss(res: dict[str, Any]) -> None:
    check_mission(res)
    # the faults were there: the daemon measured the loss on both links (MAVLink sequence gaps)
    assert _link_loss_pct(res, "copter") > 10 and _link_loss_pct(res, "rover") > 10, res["final"]["vehicles"]


def check_cut(res: dict[str, Any]) -> None:
    check_mission(res)
    # /status showed the link down during the cut, and the notes said so
    assert "copter_link_lost" in res["seen"], res["seen"]
    assert _after(res, "cut", "copter link lost") is not None, res["notes"]
    # the relay saw the daemon connect again; the daemon re-verified the survey, did not re-upload it
    assert res["relay"].accepted >= 2, res["relay"]
    assert _after(res, "cut", "copter link regained") is not None, res["notes"]
    assert _after(res, "cut", "copter mission verified (link regained)") is not None, res["notes"]
    assert not _told(res, "copter mission differs"), res["notes"]
    assert sum(n.startswith("survey uploaded") for n in res["notes"]) == 1 + sum(
        n.startswith("replanning the survey") for n in res["notes"]), res["notes"]
    # the survey went on (the copter flies it by itself), its pictures were mapped, the daemon saw it end
    assert res["seen"]["seq_after"] > res["seen"]["seq_at_cut"], res["seen"]
    assert res["final"]["pipeline"]["images_ingested"] > res["seen"]["images_at_cut"], res["final"]["pipeline"]
    assert _after(res, "cut", "survey flight finished") is not None, res["notes"]


def check_reboot(res: dict[str, Any]) -> None:
    check_mission(res)
    assert res["seen"]["reboot_ack"] == 0, res["seen"]  # MAV_RESULT_ACCEPTED
    assert "rover_disarmed" in res["seen"] and "rover_driving_again" in res["seen"], res["seen"]
    assert _after(res, "reboot", "rover rebooted") is not None, res["notes"]
    assert any(_after(res, "reboot", f"rover mission {w}") is not None for w in ("verified (after a reboot)",
                                                                                 "restored and verified")), res["notes"]
    assert _after(res, "reboot", "rover: driving the route again after its reboot") is not None, res["notes"]
    assert res["seen"].get("told_in_status"), "the reboot never showed in /status notes"


def check_second_gcs(res: dict[str, Any]) -> None:
    check_mission(res)
    seen = res["seen"]
    assert seen["stall"].requests_ignored > 0 and seen["other_ack"] == 0 and seen["at_goal_ack"] == 0, seen
    # DENIED while the other GCS held the rover, retried, and uploaded (verified) once it let go
    assert _after(res, "stall", "MAV_MISSION_DENIED") is not None, res["notes"]
    assert _after(res, "release", "rover route uploaded") is not None, res["notes"]
    # mid-drive: its route put back (count check, then replanned from there; or the next push)
    assert (_after(res, "other mission", "rover mission restored and verified") is not None
            or _after(res, "other mission", "rover route uploaded") is not None), res["notes"]
    # at the goal: the count check noticed the other mission and put ours back
    assert _after(res, "other mission at the goal",
                  "rover mission differs from the one uploaded (mission count changed") is not None, res["notes"]
    assert _after(res, "other mission at the goal", "rover mission restored and verified") is not None, res["notes"]
