"""The world sweep's table (bench/demo_worlds.py): per-world road and time figures, median and worst totals."""

from __future__ import annotations

import importlib.util
import pathlib

import pytest

_PATH = pathlib.Path(__file__).resolve().parents[1] / "bench" / "demo_worlds.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_demo_worlds", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _row(seed, off, exc, length, ttg, oracle, *, reached=True, crossed=0, left=None):
    if left is None and exc is not None:
        left = exc > 3.0
    return {"seed": seed, "rc": 0, "wall_s": 100.0, "reached": reached, "crossed": crossed, "crossed_kinds": "",
            "off_road": off, "max_excursion_m": exc, "left_road": left,
            "length_ratio": length, "time_to_goal_s": ttg, "oracle_time_s": oracle,
            "time_ratio": None if ttg is None else ttg / oracle, "ingested": 10, "written": 12, "stretches": {}}


ROWS = [
    _row(1, 0.0, 1.0, 1.05, 400.0, 200.0),
    _row(2, 0.117, 14.2, 1.30, 900.0, 300.0),     # the worst for every figure
    _row(3, 0.004, 2.0, 1.10, 500.0, 250.0),
    _row(4, None, None, None, None, 250.0, reached=False),  # no summary figures
]


def test_totals_give_the_median_and_the_worst_world_of_each_figure(bench) -> None:
    t = bench.totals(ROWS)
    assert t["off_road"] == {"median": 0.004, "worst": 0.117, "worst_seed": 2, "n": 3}
    assert t["max_excursion_m"] == {"median": 2.0, "worst": 14.2, "worst_seed": 2, "n": 3}
    assert t["length_ratio"]["median"] == pytest.approx(1.10) and t["length_ratio"]["worst"] == 1.30
    assert t["time_ratio"] == {"median": 2.0, "worst": 3.0, "worst_seed": 2, "n": 3}


def test_the_table_states_the_tolerance_and_prints_the_figures(bench) -> None:
    lines = bench.table_lines(ROWS, "500x400")
    header = lines[2]
    assert "> 3 m from the true road surface, 1 m samples" in header
    assert "largest excursion m" in header and "time / oracle" in header
    row2 = next(ln for ln in lines if ln.startswith("| 2 |"))
    cells = [c.strip() for c in row2.strip("|").split("|")]
    assert cells[3:10] == ["11.7%", "14.2", "yes", "1.30", "900", "300", "3.00"]
    row4 = next(ln for ln in lines if ln.startswith("| 4 |"))
    assert [c.strip() for c in row4.strip("|").split("|")][3:6] == ["-", "-", "-"]
    text = "\n".join(lines)
    assert "3/4 reached the goal with 0 blockages crossed, 2/4 of them without leaving the road" in text
    assert "| track off road | 0.4% | 11.7% (2) | 3 |" in text
    assert "| largest excursion m | 2.0 | 14.2 (2) | 3 |" in text
    assert "| time to goal/oracle | 2.00 | 3.00 (2) | 3 |" in text


def test_no_worlds_with_a_figure(bench) -> None:
    t = bench.totals([_row(5, None, None, None, None, 1.0, reached=False)])
    assert t["time_ratio"] == {"median": None, "worst": None, "worst_seed": None, "n": 0}
    assert "| time to goal/oracle | - | - | 0 |" in "\n".join(bench.table_lines([], "1x1"))
