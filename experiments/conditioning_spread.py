"""How much of the conditioning ablation is sampling noise: the three conditioning settings of
``predict-ablation`` (RGB-D, the same net without RGB-D, a separately trained unconditional
net), each scored with several sampling seeds on the same test house.

    python experiments/conditioning_spread.py \
        --checkpoint experiments/results/predictor/conditional/model \
        --out experiments/results/predictor/conditional/seed_spread.json
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

SCORES = ("f1", "f1_unobserved", "mmd")


def main() -> None:
    from scenesense_explore.predictor import Predictor
    from scenesense_explore.predictor.evaluation import evaluate_predictor, load_eval_data

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, required=True, help="a conditional model")
    parser.add_argument("--unconditional", type=Path, default=None, help="default: shipped")
    parser.add_argument("--shard", type=Path, default=Path("runs/data/test/test_house00009.npz"))
    parser.add_argument("--max-samples", type=int, default=48)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()

    data = load_eval_data(args.shard, args.max_samples)
    conditional, unconditional = Predictor.load(args.checkpoint), Predictor.load(args.unconditional)
    settings = {
        "rgbd": (conditional, True),
        "no rgbd": (conditional, False),
        "uncond net": (unconditional, False),
    }
    result = {"shard": args.shard.name, "frames": len(data.gt), "settings": {}}
    for name, (predictor, use_rgbd) in settings.items():
        runs = [
            evaluate_predictor(
                predictor, data, seed=seed, use_rgbd=use_rgbd, with_fid=False, progress=False
            )["model"]
            for seed in range(args.seeds)
        ]
        result["settings"][name] = {
            score: {
                "per_seed": [round(r[score], 4) for r in runs],
                "mean": round(statistics.mean(r[score] for r in runs), 4),
            }
            for score in SCORES
        }
        print(name, {s: v["mean"] for s, v in result["settings"][name].items()})
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
