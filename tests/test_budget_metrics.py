"""Budget-limited coverage: coverage after time and path-length budgets (absolute and per
100 m² of reachable floor), time to 99 %, the area under the coverage curve, and their place
in sweep summaries and reports."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scenesense_explore.metrics import (
    BUDGET_PATHS_M,
    BUDGET_PATHS_M_PER_100M2,
    BUDGET_TIMES_S,
    BUDGET_TIMES_S_PER_100M2,
    EpisodeRecorder,
    budget_figures,
    budget_keys,
    coverage_after,
    coverage_auc,
)
from scenesense_explore.runners.sweep import SweepConfig, append_row, prepare_folder
from scenesense_explore.runners.sweep_report import episode_value, summarise, write_report


def record(coverage, time_limit_s=100.0, reachable_floor_m2=200.0, dt=1.0, speed=1.0):
    """A recorder fed one row per coverage value, ``dt`` s apart, driving along x at
    ``speed`` m/s; floor-area coverage is twice the 3-D coverage (at most 1)."""
    rec = EpisodeRecorder(max_speed=1.0, time_limit_s=time_limit_s)
    for i, c in enumerate(coverage):
        info = {
            "sim_time_s": dt * i,
            "coverage": c,
            "area_coverage": min(1.0, 2 * c),
            "reachable_floor_m2": reachable_floor_m2,
            "floor_area_m2": 0.0,
            "pose": (speed * dt * i, 0.0, 0.0),
            "collisions": 0,
            "collision_time_s": 0.0,
        }
        rec.step(info, speed, waiting=False)
    return rec


def test_budget_figures_of_a_known_curve():
    # coverage t / 100 for t = 0..50 s at 1 m/s (path length = time), then the episode ends
    m = record([t / 100 for t in range(51)]).summary()
    assert m["coverage_at_30s"] == pytest.approx(0.30)
    assert m["area_coverage_at_30s"] == pytest.approx(0.60)
    assert m["coverage_at_60s"] == pytest.approx(0.50)  # past the end: the final coverage
    assert m["coverage_at_120s"] is None and m["coverage_at_240s"] is None  # past the limit
    assert m["coverage_at_10m"] == pytest.approx(0.10)
    assert m["coverage_at_40m"] == pytest.approx(0.40)
    assert m["coverage_at_80m"] == pytest.approx(0.50)  # drove 50 m in all
    # 200 m² of reachable floor: budgets of 60 s, 120 s (past the limit), 20 m and 40 m
    assert m["coverage_at_30s_per_100m2"] == pytest.approx(0.50)
    assert m["coverage_at_60s_per_100m2"] is None
    assert m["coverage_at_10m_per_100m2"] == pytest.approx(0.20)
    assert m["area_coverage_at_20m_per_100m2"] == pytest.approx(0.80)
    # each row holds for 1 s: sum of t / 100 over t < 50, then 0.5 for the last 50 s
    assert m["coverage_auc"] == pytest.approx((12.25 + 25.0) / 100)
    assert m["time_to_99_s"] is None and m["distance_to_99_m"] is None
    assert m["area_time_to_99_s"] == pytest.approx(50.0)  # floor area t / 50
    assert m["time_to_90_s"] is None and m["area_time_to_90_s"] == pytest.approx(45.0)


def test_time_to_99_and_the_unreached_level():
    m = record([0.0, 0.5, 0.98, 0.99, 1.0]).summary()
    assert m["time_to_99_s"] == pytest.approx(3.0) and m["distance_to_99_m"] == pytest.approx(3.0)
    assert m["area_time_to_99_s"] == pytest.approx(1.0)
    # a level never reached is None in metrics.json and counts at the time limit in sweeps,
    # as the other levels do; a budget not measured is nan there
    unreached = record([0.0, 0.5]).summary()
    row = {"metrics": unreached, "coverage": [0.0, 0.5]}
    assert episode_value(row, "time_to_99_s", 300.0) == 300.0
    assert np.isnan(episode_value(row, "coverage_at_60s_per_100m2", 300.0))
    assert np.isnan(episode_value(row, "area_coverage_at_30s", 300.0))  # no floor-area trace


def test_budgets_without_a_time_limit_or_a_reachable_floor():
    m = record([0.1, 0.2], time_limit_s=None, reachable_floor_m2=0.0).summary()
    assert m["coverage_auc"] is None and m["area_coverage_auc"] is None
    assert m["coverage_at_240s"] == pytest.approx(0.2)  # no limit: every time budget counts
    for b in BUDGET_TIMES_S_PER_100M2:
        assert m[f"coverage_at_{b}s_per_100m2"] is None
    for b in BUDGET_PATHS_M_PER_100M2:
        assert m[f"area_coverage_at_{b}m_per_100m2"] is None
    empty = EpisodeRecorder(max_speed=1.0, time_limit_s=10.0).summary()
    assert empty["coverage_at_30s"] is None and empty["coverage_at_10m"] == 0.0
    assert empty["coverage_auc"] == 0.0


def test_every_budget_key_is_in_the_summary():
    m = record([0.1, 0.2]).summary()
    for trace in ("coverage", "area_coverage"):
        assert set(budget_keys(trace)) | {f"{trace}_auc"} <= set(m)


def test_auc_of_simple_curves():
    assert coverage_auc([0.0], [1.0], 60.0) == 1.0  # everything seen at t = 0
    assert coverage_auc([0.0, 30.0], [0.0, 1.0], 60.0) == pytest.approx(0.5)
    assert coverage_auc([0.0, 30.0, 90.0], [0.0, 1.0, 0.0], 60.0) == pytest.approx(0.5)
    assert coverage_auc([], [], 60.0) == 0.0


@st.composite
def traces(draw):
    """A monotone coverage trace: times, cumulative path lengths and coverage per row."""
    n = draw(st.integers(1, 40))
    dt = draw(st.lists(st.floats(0.0, 5.0), min_size=n, max_size=n))
    steps = draw(st.lists(st.floats(0.0, 3.0), min_size=n, max_size=n))
    gains = draw(st.lists(st.floats(0.0, 0.2), min_size=n, max_size=n))
    t = np.cumsum(dt) - dt[0]
    return t, np.cumsum(steps) - steps[0], np.minimum(np.cumsum(gains), 1.0)


@given(
    traces(),
    st.floats(0.0, 300.0),
    st.floats(0.0, 300.0),
    st.floats(1.0, 2000.0),
    st.floats(1, 600),
)
def test_a_larger_budget_never_sees_less(trace, a, b, floor_m2, limit_s):
    t, distance, cov = trace
    small, large = sorted((a, b))
    assert coverage_after(t, cov, small) <= coverage_after(t, cov, large)
    assert coverage_after(distance, cov, small) <= coverage_after(distance, cov, large)
    m = budget_figures(t, distance, {"coverage": cov}, floor_m2, limit_s)
    for budgets, unit in (
        (BUDGET_TIMES_S, "s"),
        (BUDGET_PATHS_M, "m"),
        (BUDGET_TIMES_S_PER_100M2, "s_per_100m2"),
        (BUDGET_PATHS_M_PER_100M2, "m_per_100m2"),
    ):
        values = [m[f"coverage_at_{x}{unit}"] for x in budgets]
        measured = [v for v in values if v is not None]
        assert measured == sorted(measured)
        assert values[: len(measured)] == measured  # only budgets past the limit are None
    assert 0.0 <= m["coverage_auc"] <= cov[-1] + 1e-12  # a mean of the coverage over time


@given(
    st.lists(st.tuples(st.floats(0.0, 10.0), st.floats(0.0, 1.0)), min_size=1, max_size=40),
    st.floats(0.01, 1000.0),
)
def test_auc_lies_in_0_1(rows, limit_s):
    t = np.cumsum([dt for dt, _ in rows])
    auc = coverage_auc(t - t[0], [c for _, c in rows], limit_s)
    assert 0.0 <= auc <= 1.0


# ---------------------------------------------------------------------- sweep report
CONFIG = {
    "time_limit_s": 30.0,
    "coverage_target": 0.99,
    "seeds": 2,
    "houses": {"seeds": [9]},
    "latency": [{"name": "zero", "kind": "zero"}],
    "methods": [{"name": "conservative"}, {"name": "optimistic"}],
}


def _rows(config: SweepConfig) -> list[dict]:
    """Two episodes per method from ``record``: optimistic covers twice as fast."""
    rows = []
    for job in config.jobs():
        rate = 0.02 if job["name"] == "optimistic" else 0.01
        rec = record([min(1.0, rate * t * (1 + job["seed"])) for t in range(31)], 30.0)
        rows.append(
            {
                "job": job,
                "metrics": rec.summary(),
                "coverage": rec.coverage,
                "area_coverage": rec.area_coverage,
                "timing": {},
                "error": None,
                "code_version": {"package": "test"},
            }
        )
    return rows


def test_the_budget_figures_appear_in_the_sweep_summary():
    config = SweepConfig.from_dict(CONFIG)
    summary = summarise(config, _rows(config), "zero")
    ref, opt = summary["methods"]["conservative"], summary["methods"]["optimistic"]
    # conservative: 0.01 and 0.02 per second; optimistic twice that
    assert ref["coverage_at_30s"] == pytest.approx(0.45)
    assert ref["coverage_at_10m"] == pytest.approx(0.15)
    assert ref["area_coverage_at_30s"] == pytest.approx(0.8)  # from the floor-area trace
    assert ref["coverage_at_10m_per_100m2"] == pytest.approx(0.30)  # 20 m on 200 m²
    assert "coverage_at_60s" not in ref  # past the sweep's time limit
    assert opt["time_to_99_s"] == pytest.approx(27.5)  # (25 s + never: the 30 s limit) / 2
    assert ref["not_reaching_99"] == 2 and opt["area_not_reaching_99"] == 0
    assert 0 < ref["coverage_auc"] < opt["coverage_auc"] < 1
    paired = opt["vs_reference"]
    assert paired["coverage_at_10m"]["ratio"] == pytest.approx(2.0)
    assert paired["coverage_at_10m"]["better"] == "higher"
    assert paired["coverage_auc"]["better"] == "higher"
    assert paired["time_to_90_s"]["better"] == "lower"
    assert "ratio" not in paired["reachable_floor_m2"]
    # a sweep that stops at 95 % is not timed to 99 %
    short = SweepConfig.from_dict({**CONFIG, "coverage_target": 0.95})
    assert "time_to_99_s" not in summarise(short, _rows(short), "zero")["methods"]["optimistic"]


def test_the_budget_figures_appear_in_the_report(tmp_path):
    config = SweepConfig.from_dict(CONFIG)
    results = prepare_folder(config, tmp_path)
    for row in _rows(config):
        append_row(results, row)
    write_report(tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["methods"]["optimistic"]["coverage_auc"] is not None
    report = (tmp_path / "report.md").read_text()
    assert "| not reaching 99 % coverage | 2 | 1 |" in report
    assert "| ratio coverage_at_10m (higher is better) | 2 [2, 2] |" in report
    assert "| ratio time_to_90_s (lower is better) |" in report
    assert (tmp_path / "coverage_zero.png").exists()
