"""``gcs demo``'s ground-truth verdict on a run: did the rover reach the goal, cross a blockage, leave the road?

The world's truth (``blockages.geojson``, ``roads_truth.png``) is read here only, after the run;
the daemon never sees it. The road check is :mod:`gcs.geo.track_truth` (the same code as the
world sweep, ``bench/demo_worlds.py``).
"""

from __future__ import annotations

import pathlib
from typing import Any

from gcs.geo.track_truth import MAX_EXCURSION_M, MAX_OFF_ROAD_SHARE, ROAD_TOL_M, load_truth, track_on_truth

__all__ = ["EXIT_FAILED", "EXIT_OK", "exit_code", "failures", "road_fields", "road_line", "summary_text", "time_line"]

#: ``gcs demo`` exit codes: 0 reached the goal, crossed no blockage and stayed on the road; 1 otherwise.
EXIT_OK, EXIT_FAILED = 0, 1

NOT_REACHED = "the rover did not reach the goal"


def road_fields(world: pathlib.Path, track_lonlat: list[tuple[float, float]], *, tol_m: float = ROAD_TOL_M,
                max_share: float = MAX_OFF_ROAD_SHARE, max_excursion_m: float = MAX_EXCURSION_M) -> dict[str, Any]:
    """The summary's road figures for a track on a world (raises OSError, ValueError, KeyError on a bad world).

    ``left_road``: more than ``max_share`` of the track (sampled every 1 m) farther than ``tol_m``
    from the true road surface, or any sample farther than ``max_excursion_m``.
    """
    truth = load_truth(world)
    a = track_on_truth(truth, track_lonlat, tol_m=tol_m)
    at = a.max_excursion_px
    return {
        "track_off_road_share": a.off_road_share, "track_max_excursion_m": a.max_excursion_m,
        "track_max_excursion_lonlat": None if at is None else [round(v, 8) for v in truth.to_lonlat(*at)],
        "track_max_excursion_px": None if at is None else [round(v, 1) for v in at],
        "track_driven_m": round(a.driven_m, 1), "track_road_tol_m": tol_m,
        "left_road_limits": {"off_road_share": max_share, "max_excursion_m": max_excursion_m},
        "left_road": a.left_road(max_share, max_excursion_m),
    }


def failures(reached: bool, crossed: list[dict[str, Any]] | None, left_road: bool | None) -> list[str]:
    """Why a run failed (empty: it passed). ``None`` for a check that could not run: it fails nothing.

    >>> failures(True, [], False)
    []
    >>> failures(True, None, True)
    ['the rover left the road']
    """
    out = []
    if not reached:
        out.append(NOT_REACHED)
    if crossed:
        out.append(f"the rover drove through {len(crossed)} blockage(s)")
    if left_road:
        out.append("the rover left the road")
    return out


def exit_code(reasons: list[str]) -> int:
    """``EXIT_OK`` when nothing failed, else ``EXIT_FAILED``."""
    return EXIT_FAILED if reasons else EXIT_OK


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f} %"


def road_line(f: dict[str, Any]) -> str:
    """One line on the road figures of :func:`road_fields`."""
    if f.get("track_off_road_share") is None:
        return "road check: no rover track"
    lon, lat = f["track_max_excursion_lonlat"]
    verdict = "the rover LEFT THE ROAD" if f["left_road"] else "the rover stayed on the road"
    return (f"road check: {_pct(f['track_off_road_share'])} of the {f['track_driven_m']:.0f} m track more than "
            f"{f['track_road_tol_m']:g} m off the true road surface, "
            f"largest excursion {f['track_max_excursion_m']:.1f} m "
            f"(at {lat:.6f}, {lon:.6f}): {verdict}")


def time_line(f: dict[str, Any]) -> str:
    """One line on the time figures (:func:`gcs.commands.demo_track.time_figures` plus the inputs)."""
    def s(v: float | None) -> str:
        return "-" if v is None else f"{v:.0f} s"

    ratio = f.get("time_ratio")
    return (f"time to goal {s(f.get('time_to_goal_s'))} (rover clock, from the mission start) vs oracle "
            f"{s(f.get('oracle_time_s'))} ({f.get('true_shortest_m') or '-'} m true shortest route at "
            f"{f.get('cruise_speed_m_s') or '-'} m/s)" + (f": x{ratio:.2f}" if ratio is not None else ""))


def _rel(path: str, base: pathlib.Path) -> str:
    try:
        return str(pathlib.Path(path).relative_to(base))
    except ValueError:
        return str(path)


def summary_text(summary: dict[str, Any], record: pathlib.Path, outputs: list[str]) -> str:
    """The few lines ``gcs demo`` ends on (stdout): the verdict and its figures, and where the files are.

    ``summary`` is the record written to ``record`` (``demo_summary.json``, which alone holds the
    track and every figure); ``outputs`` the paths of the main outputs found.
    """
    reasons = list(summary.get("failures") or [])
    if summary.get("stuck_reason"):
        reasons = [r + f": {summary['stuck_reason']}" if r == NOT_REACHED else r for r in reasons] \
            or [summary["stuck_reason"]]
    elif summary.get("timed_out"):
        reasons = [r + " before the timeout" if r == NOT_REACHED else r for r in reasons] or ["timed out"]
    if reasons:
        head = "FAILED: " + "; ".join(reasons) + (" (it did reach the goal)" if summary.get("reached_goal") else "")
    else:
        head = "PASSED: the rover reached the goal, crossed no blockage and stayed on the road"
    lines = [f"gcs demo {head}"]
    crossed = summary.get("blockages_crossed")
    lines.append("  blockages crossed: " + ("not checked (no readable blockages.geojson)" if crossed is None
                                            else ", ".join(f"{c.get('kind', '?')} #{c.get('id', '?')}"
                                                           for c in crossed) or "none"))
    if "track_off_road_share" in summary:
        lines.append("  " + road_line(summary))
    else:
        lines.append("  road check: not run (no readable roads_truth.png)")
    if "time_source" in summary:
        lines.append("  " + time_line(summary))
    p = summary.get("pipeline") or {}
    if p:
        lines.append(f"  pipeline: survey {p.get('survey_status', '?')}, {p.get('images_ingested', 0)} images "
                     f"({p.get('frames_registered', 0)} registered, {p.get('frames_geotag', 0)} placed by GPS), "
                     f"roads {p.get('road_km') or 0:.2f} km, route {p.get('route_status', '?')}, "
                     f"{p.get('replans', 0)} replans" + (f"; last error: {p['last_error']}" if p.get("last_error") else ""))
    wall = summary.get("wall_s")
    lines.append(f"  outputs in {record.parent}"
                 + (f": {', '.join(_rel(o, record.parent) for o in outputs)}" if outputs else " (none found)")
                 + (f" ({wall:.0f} s wall)" if wall is not None else ""))
    lines.append(f"  full record (figures, track): {record}")
    return "\n".join(lines)
