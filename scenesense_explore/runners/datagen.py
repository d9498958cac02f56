"""Training data for the predictor: the explorer drives through houses of a split and, once
per ``record_every_s`` of simulated time, records the local running-map crop, the matching
ground-truth crop, the RGB-D points in the crop frame and the pose. One shard per house.

Houses take turns between the ``policies`` that drive them, so the model sees the partial maps
of more than one planner and loop. Shards already in the folder are kept (a stopped run
resumes), and several runs over disjoint seeds may share a folder: the index lists them all."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scenesense_explore.houses import GENERATORS, generate_house, make_house, seeds_for, split_of
from scenesense_explore.mapping import PAPER_CROP_SHAPE
from scenesense_explore.predictor.data import write_shard
from scenesense_explore.robots import DEFAULT_ROBOT, RobotSpec, robot_preset
from scenesense_explore.runners.episode import (
    EpisodeConfig,
    LatencyModel,
    LoopConfig,
    run_episode,
)
from scenesense_explore.sensors import CameraConfig

# name -> (method, loop kind): the planners whose partial maps datagen records
DATAGEN_POLICIES: dict[str, tuple[str, str]] = {
    "conservative": ("conservative", "stop_and_plan"),
    "optimistic": ("optimistic", "stop_and_plan"),
    "conservative-rh": ("conservative", "receding_horizon"),
    "optimistic-rh": ("optimistic", "receding_horizon"),
}
INDEX_FILE = "index.json"


@dataclass(frozen=True)
class DatagenConfig:
    """Seconds of simulated time and counts."""

    split: str = "train"
    houses: int = 24
    first_seed: int = 0
    episode_time_s: float = 150.0
    record_every_s: float = 1.0
    points: int = 2048  # RGB-D points kept per sample (random subsample); 0: none, as
    # unconditional models need (shards are then about a third of the size)
    seed: int = 0
    generator: str = "default"  # the procedural houses' setting (houses.GENERATORS)
    house_files: tuple[str, ...] = ()  # meshes or floor plans instead of the split's houses
    house_options: Mapping[str, Any] = field(default_factory=dict)  # make_house options
    policies: tuple[str, ...] = ("conservative",)  # DATAGEN_POLICIES, taking turns by house
    robot: RobotSpec = DEFAULT_ROBOT  # the platform the episodes drive (a spec or preset name)
    camera: CameraConfig | None = None  # the sensor (None: the episodes' default camera)

    def __post_init__(self) -> None:
        object.__setattr__(self, "robot", robot_preset(self.robot))
        if self.generator not in GENERATORS:
            raise ValueError(f"generator must be one of {tuple(GENERATORS)}")
        unknown = [p for p in self.policies if p not in DATAGEN_POLICIES]
        if not self.policies or unknown:
            raise ValueError(
                f"policies must be a non-empty choice from {tuple(DATAGEN_POLICIES)}, "
                f"got {self.policies}"
            )
        if self.houses < 1 or self.episode_time_s <= 0 or self.record_every_s <= 0:
            raise ValueError("houses, episode_time_s and record_every_s must be > 0")


def _recorder(cfg: DatagenConfig, rng: np.random.Generator):
    rows: dict[str, list] = {"local_map": [], "gt": [], "points": [], "pose": []}
    next_time = [0.0]

    def on_step(env) -> None:
        if env.sim_time + 1e-9 < next_time[0]:
            return
        next_time[0] += cfg.record_every_s
        pose = env.robot.pose
        first_key = env.map.crop_first_key(pose[:2], PAPER_CROP_SHAPE)
        rows["local_map"].append(env.map.crop_keys(first_key, PAPER_CROP_SHAPE))
        rows["gt"].append(env.house.ground_truth.crop_keys(first_key, PAPER_CROP_SHAPE))
        rows["pose"].append(pose.astype(np.float32))
        if cfg.points:
            rows["points"].append(_crop_points(env, first_key, cfg.points, rng))

    return rows, on_step


def _crop_points(env, first_key: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` of the frame's RGB-D points inside the crop, in the crop frame (random subset)."""
    origin = first_key * env.map.voxel_size
    xyz, rgb = env.frame.points()
    local = xyz - origin
    extent = np.array(PAPER_CROP_SHAPE) * env.map.voxel_size
    keep = np.all((local >= 0) & (local < extent), axis=1)
    pts = np.concatenate([local[keep], rgb[keep]], axis=1).astype(np.float32)
    if len(pts) == 0:
        pts = np.zeros((1, 6), np.float32)
    return pts[rng.choice(len(pts), size=n, replace=len(pts) < n)]


def generate(cfg: DatagenConfig, out: Path, progress: bool = True) -> list[Path]:
    """Write one shard per house to ``out`` (skipping shards already there) and an index."""
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    if cfg.house_files:
        houses = [(Path(p).stem, i, p, i) for i, p in enumerate(cfg.house_files)]
    else:
        seeds = seeds_for(cfg.split, cfg.houses, start=cfg.first_seed)
        tag = "" if cfg.generator == "default" else f"{cfg.generator}_"
        # the policy goes by the house's place in its split, whichever run records it
        before = sum(split_of(s) == cfg.split for s in range(cfg.first_seed))
        houses = [
            (f"{tag}{cfg.split}_house{seed:05d}", seed, seed, before + i)
            for i, seed in enumerate(seeds)
        ]
    written = []
    what = "files" if cfg.house_files else cfg.split
    bar = tqdm(houses, desc=f"datagen {what}", unit="house", disable=not progress)
    for name, seed, spec, number in bar:
        path = out / f"{name}.npz"
        if path.exists():
            written.append(path)
            continue
        rng = np.random.default_rng([cfg.seed, seed])
        rows, on_step = _recorder(cfg, rng)
        policy = cfg.policies[number % len(cfg.policies)]
        method, loop = DATAGEN_POLICIES[policy]
        episode = EpisodeConfig(
            seed=cfg.seed + seed,
            method=method,
            loop=LoopConfig(kind=loop),
            latency=LatencyModel("zero"),
            time_limit_s=cfg.episode_time_s,
            coverage_target=1.0,
            robot=cfg.robot,
            **({} if cfg.camera is None else {"camera": cfg.camera}),
        )
        if cfg.house_files:
            house = make_house(spec, **cfg.house_options)
        else:
            house = generate_house(spec, GENERATORS[cfg.generator])
        run_episode(house, episode, on_step=on_step)
        tmp = path.with_suffix(".tmp.npz")
        write_shard(
            tmp,
            np.stack(rows["local_map"]),
            np.stack(rows["gt"]),
            np.stack(rows["points"]) if rows["points"] else None,
            pose=np.stack(rows["pose"]),
            policy=np.array(policy),
        )
        tmp.replace(path)
        written.append(path)
    _write_index(out, cfg, written)
    return written


def _write_index(out: Path, cfg: DatagenConfig, written: list[Path]) -> None:
    """``index.json``: this run's config and shards, beside those of earlier runs into ``out``
    (kept when their shards are still there)."""
    path = out / INDEX_FILE
    runs = []
    if path.is_file():
        try:
            old = json.loads(path.read_text())
            runs = old.get("runs", [{"config": old.get("config"), "shards": old.get("shards")}])
        except (ValueError, AttributeError):
            runs = []
    names = [p.name for p in written]
    this = json.loads(json.dumps(asdict(cfg)))  # as stored: tuples read back as lists
    # a run repeated replaces itself; runs whose shards were deleted are forgotten
    runs = [
        r
        for r in runs
        if r.get("config") != this and all((out / n).exists() for n in r.get("shards") or [])
    ]
    runs.append({"config": this, "shards": names})
    present = sorted({n for r in runs for n in r["shards"]})
    index = {"config": this, "shards": names, "all_shards": present, "runs": runs}
    path.write_text(json.dumps(index, indent=2))
