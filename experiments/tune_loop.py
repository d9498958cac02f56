"""Choose the receding-horizon loop's replanning period and switching margin, and the frontier
explorer's turn cost, on validation houses (seed % 10 == 8), never on the test houses the
results report.

    python experiments/tune_loop.py --houses 5 --out experiments/results/loop

Every setting runs both baselines on the same houses and seeds under a fixed planning latency
(deterministic, so episodes run in parallel); the stop-and-plan loop is the reference row.
The choice minimises the mean over both methods of time to 90 % plus stop time (lower is
better for both), reported with each setting's figures.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from episodes import figure, mean, run_jobs

METHODS = ("conservative", "optimistic")
KEYS = ("time_to_90_s", "stop_time_s", "stops", "pause_time_s", "collisions", "min_clearance_m")


def main() -> None:
    from scenesense_explore.houses import seeds_for

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--houses", type=int, default=5)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--periods", type=float, nargs="+", default=[0.25, 0.5, 1.0])
    parser.add_argument("--margins", type=float, nargs="+", default=[0.2, 0.5])
    parser.add_argument("--turn-costs", type=float, nargs="+", default=[0.5, 1.5])
    parser.add_argument("--latency-s", type=float, default=0.05, help="fixed planning latency")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--time-limit", type=float, default=300.0)
    parser.add_argument("--out", type=Path, default=Path("experiments/results/loop"))
    args = parser.parse_args()
    houses = seeds_for("val", args.houses)
    loops = [{"kind": "stop_and_plan"}] + [
        {"kind": "receding_horizon", "replan_period_s": p, "switch_margin": m}
        for p, m in itertools.product(args.periods, args.margins)
    ]
    settings = [
        {"loop": loop, "planner_settings": {"turn_cost": c}}
        for c in args.turn_costs
        for loop in loops
    ]
    jobs = [
        {
            "house": house,
            "seed": seed,
            "method": method,
            **setting,
            "latency": {"kind": "fixed", "fixed_s": args.latency_s},
            "time_limit_s": args.time_limit,
        }
        for setting in settings
        for house in houses
        for seed in range(args.seeds)
        for method in METHODS
    ]
    rows = run_jobs(jobs, args.out / "tuning.jsonl", args.workers, "tuning")
    table, scores = [], {}
    for setting in settings:
        name = json.dumps(setting, sort_keys=True)
        sub = [
            r
            for r in rows
            if r["metrics"]
            and r["job"]["loop"] == setting["loop"]
            and r["job"]["planner_settings"] == setting["planner_settings"]
        ]
        fig = {k: mean([figure(r, k) for r in sub]) for k in KEYS}
        score = fig["time_to_90_s"] + fig["stop_time_s"]
        if setting["loop"]["kind"] == "receding_horizon":
            scores[name] = score
        table.append({**setting, "episodes": len(sub), "score": score, **fig})
    best = json.loads(min(scores, key=scores.get))
    result = {
        "houses": houses,
        "seeds": args.seeds,
        "latency_s": args.latency_s,
        "chosen": best,
        "settings": table,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "tuning.json").write_text(json.dumps(result, indent=2))
    for row in table:
        print(row)
    print("chosen:", best)


if __name__ == "__main__":
    main()
