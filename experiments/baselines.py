"""The two baselines in the old and the new exploration loop, on the same test houses and
seeds: time to 50/80/90 % coverage, stops, pauses, collisions, clearance and path length, with
paired ratios (same house and seed) and 95 % bootstrap intervals.

    python experiments/baselines.py --houses 10 --seeds 3 --out experiments/results/baselines

``measured`` latency runs one episode at a time (its planning time is this machine's wall
clock); ``zero`` is deterministic and runs on ``--workers`` processes. Rerunning resumes.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from episodes import MOTION_FIGURES, TIME_FIGURES, figure, mean, run_jobs

METHODS = ("conservative", "optimistic")
LOOPS = ("stop_and_plan", "receding_horizon")
FIGURES = (
    *TIME_FIGURES,
    *MOTION_FIGURES,
    "margin_time_s",
    "path_length_m",
    "planning_ms_median",
)


def jobs_for(houses: list[int], seeds: int, latency: str, time_limit_s: float) -> list[dict]:
    return [
        {
            "house": house,
            "seed": seed,
            "method": method,
            "loop": {"kind": loop},
            "latency": {"kind": latency},
            "time_limit_s": time_limit_s,
        }
        for house in houses
        for seed in range(seeds)
        for method in METHODS
        for loop in LOOPS
    ]


def compare(rows: list[dict], latency: str) -> tuple[dict, list[str]]:
    """Per method: the mean of each figure in either loop and the paired ratio new / old."""
    from scenesense_explore.metrics import paired_ratio_ci

    summary, lines = {}, []
    lines.append(f"### latency `{latency}`\n")
    lines.append("| method | figure | stop_and_plan | receding_horizon | ratio new/old [95 % CI] |")
    lines.append("|---|---|---|---|---|")
    for method in METHODS:
        by_loop = {
            loop: {
                (r["job"]["house"], r["job"]["seed"]): r
                for r in rows
                if r["job"]["method"] == method
                and r["job"]["loop"]["kind"] == loop
                and r["metrics"]
            }
            for loop in LOOPS
        }
        pairs = sorted(set(by_loop[LOOPS[0]]) & set(by_loop[LOOPS[1]]))
        summary[method] = {"pairs": len(pairs)}
        for key in FIGURES:
            old = [figure(by_loop[LOOPS[0]][p], key) for p in pairs]
            new = [figure(by_loop[LOOPS[1]][p], key) for p in pairs]
            ratio, lo, hi = paired_ratio_ci(new, old) if pairs else (float("nan"),) * 3
            summary[method][key] = {
                "stop_and_plan": mean(old),
                "receding_horizon": mean(new),
                "ratio": ratio,
                "ci95": [lo, hi],
            }
            lines.append(
                f"| {method} | {key} | {mean(old):.3f} | {mean(new):.3f} | "
                f"{ratio:.3f} [{lo:.3f}, {hi:.3f}] |"
            )
        for loop in LOOPS:
            unreached = sum(by_loop[loop][p]["metrics"]["time_to_90_s"] is None for p in pairs)
            summary[method][f"unreached_90_{loop}"] = unreached
        lines.append(
            f"| {method} | episodes not reaching 90 % (counted at the time limit) | "
            f"{summary[method]['unreached_90_stop_and_plan']} | "
            f"{summary[method]['unreached_90_receding_horizon']} | |"
        )
    failed = [r for r in rows if r["error"]]
    summary["failed_episodes"] = len(failed)
    lines.append(f"\n{len(failed)} episodes failed.\n")
    return summary, lines


def main() -> None:
    from scenesense_explore.houses import seeds_for

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--houses", type=int, default=10)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--latency", nargs="+", default=["measured", "zero"])
    parser.add_argument("--workers", type=int, default=2, help="for deterministic latency")
    parser.add_argument("--time-limit", type=float, default=300.0)
    parser.add_argument("--out", type=Path, default=Path("experiments/results/baselines"))
    args = parser.parse_args()
    houses = seeds_for("test", args.houses)
    summary = {
        "houses": houses,
        "seeds": list(range(args.seeds)),
        "time_limit_s": args.time_limit,
        "machine": f"{platform.machine()}, {platform.processor() or 'cpu'}, "
        f"{__import__('os').cpu_count()} cores",
    }
    table = ["# Old loop (stop_and_plan) against the new loop (receding_horizon)\n"]
    for latency in args.latency:
        workers = 1 if latency == "measured" else args.workers
        jobs = jobs_for(houses, args.seeds, latency, args.time_limit)
        rows = run_jobs(jobs, args.out / f"episodes_{latency}.jsonl", workers, latency)
        summary[latency], lines = compare(rows, latency)
        table += lines
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    (args.out / "table.md").write_text("\n".join(table) + "\n")
    print("\n".join(table))


if __name__ == "__main__":
    main()
