"""Time to generate one procedural house with its ground truth, against the 2 s budget, and
the same per generator setting (the large worlds included) in seconds per 100 m² of floor.

    python benchmarks/houses.py             # 30 default houses, 30 per generator setting
"""

from __future__ import annotations

import json
import time

import numpy as np

from scenesense_explore.houses import GENERATORS, House, HouseConfig, generate_house, voxelize_mesh
from scenesense_explore.houses.buildings import BuildingConfig
from scenesense_explore.predictor.hardware import cpu_facts

BUDGET_S = 2.0  # the budget: one house and its ground truth in under 2 s on a 2-core CPU
BUDGET_PER_100_M2_S = 1.0  # large worlds: well under a second per 100 m² of floor


def _timed(
    seeds: range, config: HouseConfig | BuildingConfig | None = None
) -> tuple[list[float], list[float], list[int], House]:
    """Seconds, floor areas (m²) and room counts (corridors aside) of the seeds' houses."""
    times, areas, rooms = [], [], []
    for seed in seeds:
        t0 = time.perf_counter()
        house = generate_house(seed, config)
        times.append(time.perf_counter() - t0)
        areas.append(house.floor_area)
        rooms.append(sum(r.kind not in ("corridor", "hallway") for r in house.rooms))
    return times, areas, rooms, house


def main(n: int = 30) -> dict:
    generate_house(0)  # warm imports
    times, areas, _, house = _timed(range(n))
    voxelize_mesh(house.mesh)  # compile numba once
    t0 = time.perf_counter()
    voxelize_mesh(house.mesh)
    mesh_gt_s = time.perf_counter() - t0
    generators = {}
    for name, config in GENERATORS.items():
        g_times, g_areas, g_rooms, _ = _timed(range(n), config)
        per_100 = np.array(g_times) / np.array(g_areas) * 100
        generators[name] = {
            "median_s": round(float(np.median(g_times)), 4),
            "max_s": round(float(np.max(g_times)), 4),
            "median_s_per_100_m2": round(float(np.median(per_100)), 4),
            "max_s_per_100_m2": round(float(np.max(per_100)), 4),
            "floor_area_m2_range": [round(min(g_areas), 1), round(max(g_areas), 1)],
            "rooms_range": [min(g_rooms), max(g_rooms)],
        }
    cpu = cpu_facts()
    result = {
        "benchmark": "houses",
        "houses": n,
        "median_s": round(float(np.median(times)), 4),
        "max_s": round(float(np.max(times)), 4),
        "budget_s": BUDGET_S,
        "budget_over_max": round(BUDGET_S / float(np.max(times)), 1),
        "mesh_ground_truth_s": round(mesh_gt_s, 3),
        "floor_area_m2_range": [round(min(areas), 1), round(max(areas), 1)],
        "budget_per_100_m2_s": BUDGET_PER_100_M2_S,
        "generators": generators,
        "cpu": {"model": cpu.model, "logical_cores": cpu.logical_cores},
    }
    print(
        f"{n} houses: median {result['median_s']} s, max {result['max_s']} s "
        f"({result['budget_over_max']}x under the {BUDGET_S} s budget) on {cpu.model}"
    )
    for name, g in generators.items():
        lo, hi = g["floor_area_m2_range"]
        print(
            f"  {name:>15}: {lo:.0f}-{hi:.0f} m², {g['rooms_range'][0]}-{g['rooms_range'][1]} "
            f"rooms, median {g['median_s']} s (max {g['max_s']} s), "
            f"{g['median_s_per_100_m2']} s per 100 m² (max {g['max_s_per_100_m2']})"
        )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
