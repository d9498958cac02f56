"""Planning-cycle time and fcl check rate of the frontier explorer in a large house.

A planning cycle is everything between a replanning trigger and a checked path: map band
extraction and fcl obstacle build, frontier clustering, viewpoint/gain/cost scoring, OMPL
RRTConnect and the path check. Anchors: FUEL's 100 ms replanning budget, and the project's
50 ms target. The house is the largest the generator makes (200 m², square); the map
block OMPL plans over, with its growth margin, is about 20 x 20 m.

With prediction, a cycle has a planning part (the prediction-aware explorer: BIT* with the
soft objective) and a prediction part (one batched diffusion call over the robot's window and
those of the best frontiers, K = 4), timed separately over a minute of exploration.
"""

from __future__ import annotations

import json
import time

import numpy as np

from scenesense_explore.houses import HouseConfig, generate_house
from scenesense_explore.planners import FrontierExplorer
from scenesense_explore.runners import EpisodeConfig, LatencyModel, run_episode

FUEL_BUDGET_MS = 100.0
TARGET_MS = 50.0
PREDICTIVE = "scenesense-vote"
PREDICTION_TIME_S = 60.0


def main() -> dict:
    house = generate_house(4, HouseConfig(floor_area=(195.0, 200.0), aspect=(1.0, 1.1)))
    cfg = EpisodeConfig(seed=0, latency=LatencyModel("zero"), time_limit_s=300.0)
    run_episode(house, EpisodeConfig(seed=0, latency=LatencyModel("zero"), time_limit_s=5.0))
    result = run_episode(house, cfg)  # warm kernels above, measure here
    cycles = np.array([p["compute_s"] for p in result.recorder.plans]) * 1e3
    env = result.env
    bounds = env.house.mesh.bounds
    explorer = FrontierExplorer()  # the explorer's view of the final map
    explorer.record_pose(env.robot.pose, env.map.voxel_size)
    explorer_checker = explorer.update_checker(env.map)
    rng = np.random.default_rng(0)
    pts = rng.uniform(bounds[0][:2], bounds[1][:2], size=(50_000, 2))
    t0 = time.perf_counter()
    for x, y in pts:
        explorer_checker.is_free(x, y)
    checks_per_s = len(pts) / (time.perf_counter() - t0)
    block = np.diff(explorer.grid.bounds_xy, axis=0)[0]
    out = {
        "benchmark": "planner",
        "house_m": [round(float(v), 1) for v in bounds[1][:2] - bounds[0][:2]],
        "planning_bounds_m": [round(float(v), 1) for v in block],
        "cycles": len(cycles),
        "median_cycle_ms": round(float(np.median(cycles)), 2),
        "p90_cycle_ms": round(float(np.percentile(cycles, 90)), 2),
        "max_cycle_ms": round(float(cycles.max()), 2),
        "fuel_budget_over_median": round(FUEL_BUDGET_MS / float(np.median(cycles)), 2),
        "target_ms": TARGET_MS,
        "fcl_checks_per_s": round(checks_per_s),
        "fcl_boxes": len(explorer_checker.boxes),
        "coverage_final": round(result.metrics["coverage_final"], 3),
        **with_prediction(house),
    }
    print(
        f"{len(cycles)} planning cycles: median {out['median_cycle_ms']} ms, p90 "
        f"{out['p90_cycle_ms']} ms ({out['fuel_budget_over_median']}x inside FUEL's 100 ms); "
        f"fcl {out['fcl_checks_per_s']:,} checks/s against {out['fcl_boxes']} boxes"
    )
    print(
        f"with prediction ({PREDICTIVE}, {PREDICTION_TIME_S:.0f} sim s): planning median "
        f"{out['predictive_median_cycle_ms']} ms (same planner without a layer: "
        f"{out['soft_planner_median_cycle_ms']} ms), prediction median "
        f"{out['prediction_median_ms']} ms per call of {out['prediction_windows_per_call']} "
        "windows"
    )
    print(json.dumps(out))
    return out


def with_prediction(house) -> dict:
    """The planning part and the prediction part of a cycle with predictions (zero latency:
    the robot does not wait for either), against the same OMPL planner without a layer."""
    ompl = {"ompl": {"planner": "BITstar", "iterations": 1000}}
    figures = {}
    for name, method in (("soft_planner", "conservative"), ("predictive", PREDICTIVE)):
        cfg = EpisodeConfig(
            seed=0,
            method=method,
            planner_settings=ompl,
            latency=LatencyModel("zero"),
            time_limit_s=PREDICTION_TIME_S,
        )
        m = run_episode(house, cfg).metrics
        figures[f"{name}_median_cycle_ms"] = round(m["planning_ms_median"], 2)
        figures[f"{name}_p90_cycle_ms"] = round(m["planning_ms_p90"], 2)
        if m["prediction"] is not None:
            figures["prediction_median_ms"] = round(m["prediction_ms_median"], 1)
            figures["prediction_p90_ms"] = round(m["prediction_ms_p90"], 1)
            figures["prediction_windows_per_call"] = round(
                m["predicted_windows"] / max(m["predictions"], 1), 2
            )
            figures["prediction_k"] = m["prediction"]["k"]
    return figures


if __name__ == "__main__":
    main()
