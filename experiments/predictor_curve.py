"""Validation curve of one training run: each kept checkpoint scored on the validation split
(every n-th frame, K = 4, fixed sampler steps and vote threshold), so the length of training
is chosen on validation like every other setting.

    python experiments/predictor_curve.py --run runs/predictor_variants/map-kw0.1-long \\
        --val runs/data/val --stride 8 --start scenesense_explore/predictor/weights \\
        --out experiments/results/predictor_v3/curve

Writes ``curve.json``, ``curve.csv`` and ``curve.png`` to ``--out``. ``--start`` scores the
weights the run started from (``init_from``) as its step 0.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from predictor_paired import GOAL_FALSE_FREE, GOAL_FALSE_OCCUPIED  # this script's folder
from predictor_scores import K

COLUMNS = (
    ("f1_unobserved", "F1, unobserved"),
    ("band.false_free", "band false-free"),
    ("band.false_occupied", "band false-occupied"),
    ("vote0_occupied", "band: occupied share at vote 0"),
)
GOALS = {  # the predictor's quality goals
    "f1_unobserved": 0.75,
    "band.false_free": GOAL_FALSE_FREE,
    "band.false_occupied": GOAL_FALSE_OCCUPIED,
}


def score(path: Path, data, steps: int, threshold: float, seed: int) -> dict:
    """One checkpoint's validation scores at (steps, threshold)."""
    from scenesense_explore.predictor import Predictor
    from scenesense_explore.predictor.evaluation import predict_votes
    from scenesense_explore.predictor.scores import all_scores, calibration, score_at

    predictor = Predictor.load(path)
    votes = predict_votes(predictor, data, k=K, steps=steps, seed=seed, progress=False)
    scores = all_scores(votes >= threshold, data.gt, data.local_map)
    levels = calibration(votes, data.gt, data.local_map, K)
    row = {key: score_at(scores, key) for key, _ in COLUMNS[:3]}
    row["vote0_occupied"] = levels[0]["occupied_share"]
    row["f1"] = scores["f1"]
    return row


def checkpoints(run: Path) -> list[tuple[int, Path]]:
    """(training step, directory) of every complete checkpoint of a run."""
    from scenesense_explore.predictor.training import complete_checkpoints

    return [(int(p.name.split("_")[1]), p) for p in complete_checkpoints(run / "checkpoints")]


def plot(rows: list[dict], out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    steps = [r["step"] for r in rows]
    for key, label in COLUMNS:
        (line,) = ax.plot(steps, [r[key] for r in rows], marker="o", label=label)
        if key in GOALS:
            ax.axhline(GOALS[key], color=line.get_color(), linestyle=":", linewidth=1)
    ax.set_xlabel("training steps of this run (dotted: the goals)")
    ax.set_ylabel("validation score")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main() -> None:
    from tqdm.auto import tqdm

    from scenesense_explore.predictor import load_eval_data
    from scenesense_explore.predictor.evaluation import EvalData

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="a train() output folder")
    parser.add_argument("--val", type=Path, required=True)
    parser.add_argument("--stride", type=int, default=4, help="score every n-th frame")
    parser.add_argument("--steps", type=int, default=4, help="sampler steps")
    parser.add_argument("--threshold", type=float, default=0.5, help="vote called occupied")
    parser.add_argument("--start", type=Path, default=None, help="the run's init_from weights")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    found = checkpoints(args.run)
    if args.start is not None:
        found.insert(0, (0, args.start))
    if not found:
        raise SystemExit(f"{args.run} has no complete checkpoints under checkpoints/")
    full = load_eval_data(args.val)
    data = EvalData(full.local_map[:: args.stride], full.gt[:: args.stride], None)
    rows = []
    for step, path in tqdm(found, desc="checkpoints"):
        rows.append({"step": step, **score(path, data, args.steps, args.threshold, args.seed)})
    args.out.mkdir(parents=True, exist_ok=True)
    record = {
        "run": str(args.run),
        "val": str(args.val),
        "stride": args.stride,
        "frames": len(data.gt),
        "k": K,
        "sampler_steps": args.steps,
        "threshold": args.threshold,
        "rows": rows,
    }
    (args.out / "curve.json").write_text(json.dumps(record, indent=2))
    with (args.out / "curve.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    plot(
        rows,
        args.out / "curve.png",
        f"{args.run.name}: validation ({len(data.gt)} frames), K = {K}, "
        f"{args.steps} steps, vote >= {args.threshold}",
    )
    for row in rows:
        print(json.dumps(row))


if __name__ == "__main__":
    main()
