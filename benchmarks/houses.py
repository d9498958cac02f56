"""Time to generate one procedural house with its ground truth, against the 2 s budget."""

from __future__ import annotations

import json
import time

import numpy as np

from scenesense_explore.houses import generate_house, voxelize_mesh

BUDGET_S = 2.0  # the budget: one house and its ground truth in under 2 s on a 2-core CPU


def main(n: int = 30) -> dict:
    generate_house(0)  # warm imports
    times, areas = [], []
    for seed in range(n):
        t0 = time.perf_counter()
        house = generate_house(seed)
        times.append(time.perf_counter() - t0)
        areas.append(house.floor_area)
    voxelize_mesh(house.mesh)  # compile numba once
    t0 = time.perf_counter()
    voxelize_mesh(house.mesh)
    mesh_gt_s = time.perf_counter() - t0
    result = {
        "benchmark": "houses",
        "houses": n,
        "median_s": round(float(np.median(times)), 4),
        "max_s": round(float(np.max(times)), 4),
        "budget_s": BUDGET_S,
        "budget_over_max": round(BUDGET_S / float(np.max(times)), 1),
        "mesh_ground_truth_s": round(mesh_gt_s, 3),
        "floor_area_m2_range": [round(min(areas), 1), round(max(areas), 1)],
    }
    print(
        f"{n} houses: median {result['median_s']} s, max {result['max_s']} s "
        f"({result['budget_over_max']}x under the {BUDGET_S} s budget)"
    )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
