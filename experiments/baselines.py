"""Sweep the two baselines over test houses and seeds: coverage rate, time to 90 %, pauses,
collisions. One process per episode (OMPL's random stream is seeded once per process).

    python experiments/baselines.py --houses 4 --seeds 2 --out experiments/results/baselines
"""

from __future__ import annotations

import argparse
import csv
import json
import multiprocessing as mp
from pathlib import Path

import numpy as np

KEYS = (
    "coverage_final",
    "time_to_90_s",
    "pauses",
    "pause_time_s",
    "collisions",
    "path_length_m",
    "end_reason",
)


def _episode(job: tuple[int, int, str, str]) -> dict:
    from scenesense_explore.planners import EpisodeConfig, ExplorerConfig, LatencyModel, run_episode

    house, seed, policy, latency = job
    cfg = EpisodeConfig(
        seed=seed,
        explorer=ExplorerConfig(policy=policy),
        latency=LatencyModel(latency),
        time_limit_s=600.0,
    )
    m = run_episode(house, cfg).metrics
    return {"house": house, "seed": seed, "policy": policy, **{k: m[k] for k in KEYS}}


def main() -> None:
    from tqdm import tqdm

    from scenesense_explore.houses import seeds_for

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--houses", type=int, default=4)
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--latency", default="measured", choices=["measured", "zero", "fixed"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("experiments/results/baselines"))
    args = parser.parse_args()
    jobs = [
        (h, s, p, args.latency)
        for h in seeds_for("test", args.houses)
        for s in range(args.seeds)
        for p in ("conservative", "optimistic")
    ]
    with mp.get_context("spawn").Pool(args.workers, maxtasksperchild=1) as pool:
        rows = list(tqdm(pool.imap(_episode, jobs), total=len(jobs), desc="episodes"))
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "episodes.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    summary = {
        "latency": args.latency,
        "houses": seeds_for("test", args.houses),
        "seeds": args.seeds,
    }
    for policy in ("conservative", "optimistic"):
        sub = [r for r in rows if r["policy"] == policy]
        t90 = [r["time_to_90_s"] for r in sub if r["time_to_90_s"] is not None]
        summary[policy] = {
            "episodes": len(sub),
            "reached_90_rate": sum(r["coverage_final"] >= 0.9 for r in sub) / len(sub),
            "coverage_mean": float(np.mean([r["coverage_final"] for r in sub])),
            "time_to_90_s_median": float(np.median(t90)) if t90 else None,
            "pauses_mean": float(np.mean([r["pauses"] for r in sub])),
            "pause_time_s_mean": float(np.mean([r["pause_time_s"] for r in sub])),
            "collisions_total": int(sum(r["collisions"] for r in sub)),
        }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
