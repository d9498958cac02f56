"""Running-map integration speed and agreement against OctoMap (pyoctomap) on real frames.

Both maps integrate the same sequence of 256 x 256 RGB-D frames rendered in a test house,
with the same sensor model (hit 0.85, miss 0.4, clamping 0.1 / 0.9, 0.1 m, 6 m range).
OctoMap is given the same endpoints our map bins: each return moved ``hit_nudge`` (5 mm)
along its ray, so that surfaces lying exactly on voxel boundaries (floors, ceilings) are
binned alike by both.

``--noise`` adds how well each map agrees with the house's ground truth under the ``d435``
preset's noise (sigma = 0.01 z^2, 5 % dropouts, 0.28 m minimum range; see
scenesense_explore/sensors/presets.py): 12 poses, 6 frames each turning 0.05 rad between
frames (what a robot sees in 0.6 s at 10 Hz), the same noisy frames fed to our map (which
asks a noisy camera for evidence, ``NoiseHandling``), to our map without that handling (the
single-scan OctoMap semantics it keeps for noiseless cameras) and to OctoMap at the running
map's settings. Scores, over the voxels each map observed inside the ground truth's grid:
occupied IoU and free IoU against the truth, and the share of the first layer of air above
the floor (0-0.1 m), truly free and observed, that the map marks occupied.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np

from scenesense_explore.houses import generate_house, seeds_for
from scenesense_explore.mapping import MapConfig, OccupancyMap
from scenesense_explore.sensors import CameraConfig, RGBDCamera, camera_preset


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


def our_states(m: OccupancyMap) -> dict[tuple[int, int, int], int]:
    """Every known voxel of our map, as ``octomap_states`` gives OctoMap's."""
    state, lo = m.states()
    known = np.argwhere(state >= 0)
    return {tuple(int(k) for k in key + lo): int(state[tuple(key)]) for key in known}


def truth_scores(states: dict[tuple[int, int, int], int], gt) -> dict[str, float]:
    """Occupied and free IoU against the ground truth over the observed voxels inside its
    grid, and the false-occupied share of the observed, truly free first air layer."""
    keys = np.array(list(states), dtype=np.int64).reshape(-1, 3)
    occ = np.array(list(states.values()), dtype=np.int8) == 1
    idx = keys - np.round(gt.origin / gt.voxel_size).astype(np.int64)
    inside = np.all((idx >= 0) & (idx < np.array(gt.shape)), axis=1)
    idx, occ, keys = idx[inside], occ[inside], keys[inside]
    truth = gt.occupancy[idx[:, 0], idx[:, 1], idx[:, 2]]
    air = (keys[:, 2] == 0) & ~truth  # key z = 0: 0 .. 0.1 m above the floor
    return {
        "occupied_iou": round(float((occ & truth).sum() / max(1, (occ | truth).sum())), 4),
        "free_iou": round(float((~occ & ~truth).sum() / max(1, (~occ | ~truth).sum())), 4),
        "air_false_occupied": round(float(occ[air].mean()) if air.any() else 0.0, 4),
        "voxels": len(keys),
    }


def noise_section(house, map_cfg: MapConfig, poses: int = 12, per_pose: int = 6) -> dict:
    """Agreement with the ground truth under the d435 preset's noise: our map with and
    without its noise handling, and OctoMap, fed the same frames (see the module text)."""
    import pyoctomap

    cam_cfg = camera_preset("d435")
    camera = RGBDCamera(house.mesh, cam_cfg)
    rng = np.random.default_rng(0)  # the noise's generator, as the env passes its own
    clean, noisy = [], []
    for x, y, yaw in poses_in(house, poses, seed=0):
        for i in range(per_pose):
            clean.append(camera.render(x, y, yaw + 0.05 * i))
            noisy.append(camera.render(x, y, yaw + 0.05 * i, rng=rng))
    handled_cfg = map_cfg.for_camera(cam_cfg)
    maps = {
        "ours": OccupancyMap(handled_cfg),
        "ours_single_scan": OccupancyMap(replace(handled_cfg, noise_handling=None)),
        "ours_clean_frames": OccupancyMap(map_cfg),
    }
    OccupancyMap(handled_cfg).integrate(noisy[0])  # compile the kernels before timing
    tree = pyoctomap.OcTree(map_cfg.voxel_size)
    tree.setProbHit(map_cfg.prob_hit)
    tree.setProbMiss(map_cfg.prob_miss)
    tree.setClampingThresMin(map_cfg.clamp_min)
    tree.setClampingThresMax(map_cfg.clamp_max)
    times = {"ours": [], "octomap": []}
    for frame, clean_frame in zip(noisy, clean, strict=True):
        t0 = time.perf_counter()
        maps["ours"].integrate(frame)
        times["ours"].append(time.perf_counter() - t0)
        maps["ours_single_scan"].integrate(frame)
        maps["ours_clean_frames"].integrate(clean_frame)
        points, _ = frame.points()
        if len(points):
            offset = points - frame.position
            dist = np.linalg.norm(offset, axis=1, keepdims=True)
            points = points + offset / dist * map_cfg.hit_nudge  # as the main comparison
            t0 = time.perf_counter()
            tree.insertPointCloud(
                points, frame.position, max_range=map_cfg.max_range, lazy_eval=False
            )
            times["octomap"].append(time.perf_counter() - t0)
    gt = house.ground_truth
    scores = {name: truth_scores(our_states(m), gt) for name, m in maps.items()}
    scores["octomap"] = truth_scores(octomap_states(tree, map_cfg.voxel_size), gt)
    return {
        "camera": "d435",
        "frames": len(noisy),
        "ours_ms": round(float(np.median(times["ours"])) * 1e3, 2),
        "octomap_ms": round(float(np.median(times["octomap"])) * 1e3, 2),
        **scores,
    }


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument(
        "--noise",
        action="store_true",
        help="add agreement with the ground truth under the d435 preset's depth noise",
    )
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
    if args.noise:
        result["noise"] = noise = noise_section(house, map_cfg)
        for name in ("ours", "octomap", "ours_single_scan", "ours_clean_frames"):
            n = noise[name]
            print(
                f"d435 noise, {name}: occupied IoU {n['occupied_iou']:.3f}, free IoU "
                f"{n['free_iou']:.3f}, first air layer false-occupied "
                f"{n['air_false_occupied']:.1%}"
            )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
