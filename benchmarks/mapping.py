"""Running-map integration speed and agreement against OctoMap (pyoctomap) on real frames.

Both maps integrate the same sequence of 256 x 256 RGB-D frames rendered in a test house,
with the same sensor model (hit 0.85, miss 0.4, clamping 0.1 / 0.9, 0.1 m, 6 m range).
OctoMap is given the same endpoints our map bins: each return moved ``hit_nudge`` (5 mm)
along its ray, so that surfaces lying exactly on voxel boundaries (floors, ceilings) are
binned alike by both.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from scenesense_explore.houses import generate_house, seeds_for
from scenesense_explore.mapping import MapConfig, OccupancyMap
from scenesense_explore.sensors import CameraConfig, RGBDCamera


def poses_in(house, count: int, seed: int) -> np.ndarray:
    """Poses on the navigable floor, spread over the house, random headings."""
    rng = np.random.default_rng(seed)
    gt = house.ground_truth
    nav = np.argwhere(gt.navigable(0.25, 1.0))
    pick = nav[rng.choice(len(nav), size=count, replace=False)]
    return np.c_[
        gt.centers(0)[pick[:, 0]], gt.centers(1)[pick[:, 1]], rng.uniform(-np.pi, np.pi, count)
    ]


def octomap_states(tree, res: float) -> dict[tuple[int, int, int], int]:
    """Every known voxel of an OctoMap tree, pruned leaves expanded to voxels."""
    states = {}
    for leaf in tree.begin_leafs():
        size = leaf.getSize()
        n = max(1, round(size / res))
        corner = np.asarray(leaf.getCoordinate()) - size / 2 + res / 2
        occ = 1 if tree.isNodeOccupied(leaf.current_node) else 0
        for idx in np.ndindex(n, n, n):
            key = np.floor((corner + np.asarray(idx) * res) / res).astype(int)
            states[tuple(int(k) for k in key)] = occ
    return states


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--resolution", type=int, default=256)
    args = parser.parse_args()

    import pyoctomap

    house = generate_house(seeds_for("test", 1)[0])
    cam_cfg = CameraConfig(width=args.resolution, height=args.resolution)
    map_cfg = MapConfig()
    camera = RGBDCamera(house.mesh, cam_cfg)
    frames = [camera.render(*pose) for pose in poses_in(house, args.frames, seed=0)]

    ours = OccupancyMap(map_cfg)
    OccupancyMap(map_cfg).integrate(frames[0])  # compile the kernels before timing
    trees = {}
    for mode in ("plain", "discretize"):
        tree = pyoctomap.OcTree(map_cfg.voxel_size)
        tree.setProbHit(map_cfg.prob_hit)
        tree.setProbMiss(map_cfg.prob_miss)
        tree.setClampingThresMin(map_cfg.clamp_min)
        tree.setClampingThresMax(map_cfg.clamp_max)
        trees[mode] = tree
    times = {"ours": [], "plain": [], "discretize": []}
    for frame in frames:
        points, _ = frame.points()
        offset = points - frame.position
        dist = np.linalg.norm(offset, axis=1, keepdims=True)
        inside = dist <= map_cfg.max_range
        points = np.where(inside, points + offset / dist * map_cfg.hit_nudge, points)
        t0 = time.perf_counter()
        ours.integrate(frame)
        times["ours"].append(time.perf_counter() - t0)
        for mode, tree in trees.items():
            t0 = time.perf_counter()
            tree.insertPointCloud(
                points,
                frame.position,
                max_range=map_cfg.max_range,
                lazy_eval=False,
                discretize=mode == "discretize",
            )
            times[mode].append(time.perf_counter() - t0)

    med = {k: float(np.median(v)) for k, v in times.items()}
    ref = octomap_states(trees["plain"], map_cfg.voxel_size)
    state, lo = ours.states()
    known = np.argwhere(state >= 0)
    ours_states = {tuple(int(k) for k in key + lo): int(state[tuple(key)]) for key in known}
    union = set(ref) | set(ours_states)
    same = sum(ref.get(k, -1) == ours_states.get(k, -1) for k in union)
    occ_ref = {k for k, v in ref.items() if v == 1}
    occ_ours = {k for k, v in ours_states.items() if v == 1}
    free_ref = {k for k, v in ref.items() if v == 0}
    free_ours = {k for k, v in ours_states.items() if v == 0}
    result = {
        "benchmark": "mapping",
        "frames": len(frames),
        "resolution": args.resolution,
        "ours_ms": round(med["ours"] * 1e3, 2),
        "octomap_ms": round(med["plain"] * 1e3, 2),
        "octomap_discretize_ms": round(med["discretize"] * 1e3, 2),
        "speedup_vs_octomap": round(med["plain"] / med["ours"], 1),
        "speedup_vs_octomap_discretize": round(med["discretize"] / med["ours"], 1),
        "agreement": round(same / len(union), 4),
        "occupied_iou": round(len(occ_ref & occ_ours) / max(1, len(occ_ref | occ_ours)), 4),
        "free_iou": round(len(free_ref & free_ours) / max(1, len(free_ref | free_ours)), 4),
        "voxels_compared": len(union),
    }
    r = result
    print(
        f"per frame: ours {r['ours_ms']} ms, OctoMap {r['octomap_ms']} ms (discretize "
        f"{r['octomap_discretize_ms']} ms): {r['speedup_vs_octomap']}x / "
        f"{r['speedup_vs_octomap_discretize']}x; agreement {r['agreement']:.2%}"
    )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
