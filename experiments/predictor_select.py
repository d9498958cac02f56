"""Predictor variants compared on the validation split only: for each checkpoint, every
(sampler steps, vote threshold) of the grid is scored on the same frames (every n-th of the
split), with the band error rates and the vote's calibration at the best setting.

    python experiments/predictor_select.py --val runs/data/val --stride 3 \\
        --checkpoint shipped=scenesense_explore/predictor/weights \\
        --checkpoint lean-map=runs/predictor_lean_map/model \\
        --out experiments/results/predictor_v2/selection

Writes ``selection.json`` and ``selection.md`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from predictor_scores import K, best_row, validation_grid  # this script's folder

STEPS = (3, 4, 6, 10)


def score_checkpoint(path: Path, data, steps_grid, seed: int) -> dict:
    """Every (steps, threshold) on ``data``; the best by F1 on the unobserved part."""
    from scenesense_explore.predictor import Predictor

    predictor = Predictor.load(path)
    rows, calibrations = validation_grid(predictor, data, seed, steps_grid)
    best = best_row(rows)
    return {
        "checkpoint": str(path),
        "preset": predictor.config.name,
        "training": {
            k: predictor.metadata.get(k)
            for k in ("steps", "known_weight", "band_weight", "train_samples", "wall_s", "data_dir")
        },
        "best": best,
        "calibration_at_best_steps": calibrations[best["steps"]],
        "grid": rows,
    }


def main() -> None:
    from scenesense_explore.predictor import load_eval_data
    from scenesense_explore.predictor.evaluation import EvalData
    from scenesense_explore.predictor.scores import best_trivial, score_at, trivial_scores

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--val", type=Path, required=True)
    parser.add_argument(
        "--checkpoint", action="append", required=True, help="NAME=PATH (repeatable)"
    )
    parser.add_argument("--stride", type=int, default=1, help="score every n-th frame")
    parser.add_argument("--steps", type=int, nargs="+", default=list(STEPS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--include",
        type=Path,
        default=None,
        help="a selection.json scored on the same frames: its checkpoints join the table",
    )
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    full = load_eval_data(args.val)
    data = EvalData(full.local_map[:: args.stride], full.gt[:: args.stride], None)
    trivial = trivial_scores(data.gt, data.local_map)
    rule = best_trivial(trivial)
    results = {}
    if args.include is not None:
        earlier = json.loads(args.include.read_text())
        if (earlier["val"], earlier["stride"], earlier["frames"]) != (
            str(args.val),
            args.stride,
            len(data.gt),
        ):
            raise SystemExit(f"{args.include} was scored on other frames")
        results.update(earlier["checkpoints"])
    for item in args.checkpoint:
        name, _, path = item.partition("=")
        results[name] = score_checkpoint(Path(path), data, args.steps, args.seed)
        print(name, json.dumps(results[name]["best"]))
    args.out.mkdir(parents=True, exist_ok=True)
    record = {
        "val": str(args.val),
        "frames": len(data.gt),
        "stride": args.stride,
        "best_trivial": rule,
        "trivial": trivial[rule],
        "checkpoints": results,
    }
    (args.out / "selection.json").write_text(json.dumps(record, indent=2))
    keys = (
        ("f1_unobserved", "F1 unobserved"),
        ("band.false_free", "band false-free"),
        ("band.false_occupied", "band false-occupied"),
        ("f1", "F1 whole grid"),
    )
    lines = [
        f"# Predictor variants on validation ({args.val}, {len(data.gt)} frames, every "
        f"{args.stride}th; K = {K}; best (steps, threshold) by F1 on the unobserved part)",
        "",
        "| variant | steps | threshold | s/frame | " + " | ".join(lab for _, lab in keys) + " |",
        "|---|---|---|---|" + "---|" * len(keys),
    ]
    for name, res in results.items():
        b = res["best"]
        cells = [f"{score_at(b, k):.3f}" if score_at(b, k) is not None else "-" for k, _ in keys]
        lines.append(
            f"| {name} | {b['steps']} | {b['threshold']} | {b['seconds_per_frame']} | "
            + " | ".join(cells)
            + " |"
        )
    t = trivial[rule]
    cells = [f"{score_at(t, k):.3f}" if score_at(t, k) is not None else "-" for k, _ in keys]
    lines.append(f"| trivial: {rule} | - | - | - | " + " | ".join(cells) + " |")
    lines.append("")
    for name, res in results.items():
        cal = ", ".join(
            f"{c['vote']:.2f}: {c['occupied_share']:.2f}"
            for c in res["calibration_at_best_steps"]
            if c["occupied_share"] is not None
        )
        lines.append(f"- {name}: share occupied per vote level in the band ({cal})")
    (args.out / "selection.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
