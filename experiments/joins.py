"""Rolling joins onto a new path against turning in place, in both loops, on validation houses
(seed % 10 == 8) under a fixed 0.05 s planning latency.

    python experiments/joins.py --houses 10 --out experiments/results/joins
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from episodes import figure, mean, run_jobs

SETTINGS = {
    "stop_and_plan, turn in place": {"kind": "stop_and_plan", "join_radii_m": []},
    "stop_and_plan, rolling joins": {"kind": "stop_and_plan"},
    "receding_horizon, turn in place": {"kind": "receding_horizon", "join_radii_m": []},
    "receding_horizon, rolling joins": {"kind": "receding_horizon"},
    # switches only when the path is blocked or the goal no longer wanted
    "receding_horizon, rolling joins, forced switches only": {
        "kind": "receding_horizon",
        "switch_margin": 1000.0,
    },
}
METHODS = ("conservative", "optimistic")
KEYS = ("time_to_90_s", "stop_time_s", "stops", "collisions", "min_clearance_m")


def main() -> None:
    from scenesense_explore.houses import seeds_for

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--houses", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("experiments/results/joins"))
    args = parser.parse_args()
    jobs = [
        {
            "house": house,
            "seed": 0,
            "method": method,
            "loop": loop,
            "latency": {"kind": "fixed", "fixed_s": 0.05},
            "time_limit_s": 300,
        }
        for loop in SETTINGS.values()
        for house in seeds_for("val", args.houses)
        for method in METHODS
    ]
    rows = run_jobs(jobs, args.out / "episodes.jsonl", args.workers, "joins")
    table = []
    for name, loop in SETTINGS.items():
        for method in METHODS:
            sub = [
                r
                for r in rows
                if r["metrics"] and r["job"]["loop"] == loop and r["job"]["method"] == method
            ]
            fig = {k: round(mean([figure(r, k) for r in sub]), 3) for k in KEYS}
            table.append({"setting": name, "method": method, "episodes": len(sub), **fig})
    (args.out / "table.json").write_text(json.dumps(table, indent=2))
    for row in table:
        print(row)


if __name__ == "__main__":
    main()
