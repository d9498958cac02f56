"""Prediction scores a skeptic accepts: the shipped model against trivial rules through the same
scores, in the robot's height band and as 2-D columns, with the vote's calibration; the
sampler steps and the vote threshold chosen on the validation split only, then the test split
and the generalisation sets scored once.

    scenesense-explore datagen --split val --houses 4 --out runs/data/val
    scenesense-explore datagen --split test --houses 4 --out runs/data/test
    scenesense-explore datagen --split test --houses 4 --generator wide-thin-bare \\
        --out runs/data/gen_wide_thin_bare
    scenesense-explore datagen --house experiments/data/floorplans/*.png --out runs/data/gen_office
    python experiments/predictor_scores.py --val runs/data/val --test runs/data/test \\
        --general runs/data/gen_wide_thin_bare runs/data/gen_office \\
        --out experiments/results/predictor/scores
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from predictor_paired import frame_counts, house_spread, shard_houses  # this script's folder

STEPS = (3, 6, 10)
THRESHOLDS = (0.25, 0.5, 0.75)
K = 4
ROW_KEYS = (
    ("f1_unobserved", "F1, unobserved"),
    ("band.false_free", "band false-free"),
    ("band.false_occupied", "band false-occupied"),
    ("columns.false_free", "column false-free"),
    ("columns.false_occupied", "column false-occupied"),
    ("f1", "F1, whole grid"),
)


def score_set(
    predictor,
    data,
    steps: int,
    threshold: float,
    seed: int,
    k: int = K,
    calibrated: bool = False,
    house=None,
) -> dict:
    """Scores of one set at the choice; ``calibrated``: the threshold is on the probability
    of the checkpoint's calibration, not on the raw vote; ``house`` (each frame's house):
    also each house's scores and intervals over houses."""
    from scenesense_explore.mapping import UNKNOWN
    from scenesense_explore.predictor.config import VOXEL_SIZE_M
    from scenesense_explore.predictor.evaluation import predict_votes
    from scenesense_explore.predictor.scores import (
        all_scores,
        band_errors_by_distance,
        best_trivial,
        calibration,
        called_free,
        reliability,
        trivial_scores,
    )

    if calibrated:  # before the prediction, not after it
        predictor.require_calibration()
    t0 = time.perf_counter()
    votes = predict_votes(predictor, data, k=k, steps=steps, seed=seed)
    seconds = (time.perf_counter() - t0) / len(data.gt)
    trivial = trivial_scores(data.gt, data.local_map)
    result = {"frames": len(data.gt), "k": k, "steps": steps, "threshold": threshold}
    score = votes
    if calibrated:
        score = predictor.calibrated_probability(votes, data.local_map != UNKNOWN)
        result["calibrated"] = type(predictor.calibration).__name__
        result["reliability"] = reliability(score, data.gt, data.local_map)
        result["called_free"] = called_free(score, data.gt, data.local_map, threshold)
    pred = score >= threshold
    if house is not None:
        counts = frame_counts(score, data.gt, data.local_map, threshold)
        result["houses"] = house_spread(counts, house)
    return {
        **result,
        "seconds_per_frame": round(seconds, 4),
        "model": all_scores(pred, data.gt, data.local_map),
        "calibration": calibration(votes, data.gt, data.local_map, k),
        "band_by_distance": band_errors_by_distance(pred, data.gt, data.local_map, VOXEL_SIZE_M),
        "trivial": trivial,
        "best_trivial": best_trivial(trivial),
    }


def validation_grid(predictor, data, seed: int, steps_grid=STEPS) -> tuple[list[dict], dict]:
    """Every (steps, threshold) on the validation split: the score rows (with seconds per
    frame) and, per steps, the vote's calibration."""
    from scenesense_explore.predictor.evaluation import predict_votes
    from scenesense_explore.predictor.scores import all_scores, calibration

    rows, calibrations = [], {}
    for steps in steps_grid:
        t0 = time.perf_counter()
        votes = predict_votes(predictor, data, k=K, steps=steps, seed=seed, progress=False)
        seconds = round((time.perf_counter() - t0) / len(data.gt), 4)
        calibrations[steps] = calibration(votes, data.gt, data.local_map, K)
        for threshold in THRESHOLDS:
            scores = all_scores(votes >= threshold, data.gt, data.local_map)
            rows.append(
                {"steps": steps, "threshold": threshold, "seconds_per_frame": seconds, **scores}
            )
    return rows, calibrations


def best_row(rows: list[dict]) -> dict:
    """The row with the highest F1 on the unobserved part (ties: fewer steps)."""
    return max(rows, key=lambda r: (r["f1_unobserved"], -r["steps"]))


def choose_on_validation(predictor, data, seed: int) -> tuple[dict, list[dict]]:
    """Every (steps, threshold) on the validation split; the choice maximises F1 on the
    unobserved part (ties: fewer steps)."""
    rows, _ = validation_grid(predictor, data, seed)
    best = best_row(rows)
    return {"steps": best["steps"], "threshold": best["threshold"]}, rows


def table(name: str, result: dict) -> list[str]:
    from scenesense_explore.predictor.scores import score_at

    best = result["best_trivial"]
    cells = {"model": result["model"], best: result["trivial"][best]}
    cells["unknown_is_empty (running map)"] = result["trivial"]["unknown_is_empty"]
    scored = "calibrated probability" if result.get("calibrated") else "vote"
    lines = [
        f"### {name} ({result['frames']} frames; model: {result['steps']} steps, "
        f"K = {result.get('k', K)}, "
        f"{scored} >= {result['threshold']})",
        "",
        "| score | " + " | ".join(cells) + " |",
        "|---|" + "---|" * len(cells),
    ]
    for key, label in ROW_KEYS:
        values = [score_at(c, key) for c in cells.values()]
        lines.append(
            f"| {label} | " + " | ".join("-" if v is None else f"{v:.3f}" for v in values) + " |"
        )
    if "houses" in result:
        spread = result["houses"]["house_ci95"]
        lines += [
            "",
            f"Intervals over the {len(result['houses']['per_house'])} houses (95 %, resampling "
            "whole houses): "
            + "; ".join(
                f"{key.replace('_', ' ')} [{lo:.3f}, {hi:.3f}]" for key, (lo, hi) in spread.items()
            )
            + ".",
        ]
    cal = result["calibration"]
    lines += [
        "",
        "Calibration of the vote in the band's unknown voxels (share truly occupied): "
        + ", ".join(
            f"vote {c['vote']:.2f}: {c['occupied_share']:.2f} ({c['voxels']:,} voxels)"
            for c in cal
            if c["occupied_share"] is not None
        )
        + ".",
        "",
    ]
    if "reliability" in result:
        rel = result["reliability"]
        free = result["called_free"]
        lines += [
            f"{result['calibrated']} in the band's unknown voxels: Brier {rel['brier']:.3f}, "
            f"expected calibration error {rel['ece']:.3f}; called free (below "
            f"{free['below']}): {free['share_called_free']:.1%} of them, "
            f"{free['occupied_share']:.1%} of those truly occupied. Per tenth (mean "
            "probability: share occupied): "
            + ", ".join(
                f"{r['mean_probability']:.2f}: {r['occupied_share']:.2f}" for r in rel["rows"]
            )
            + ".",
            "",
        ]
    if "band_by_distance" in result:
        lines += [*distance_table(result["band_by_distance"]), ""]
    return lines


def distance_table(rows: list[dict]) -> list[str]:
    """The band's error rates by distance to the nearest observed voxel, as markdown."""

    def cell(value) -> str:
        return "-" if value is None else f"{value:.3f}"

    from scenesense_explore.predictor.scores import span_label

    lines = [
        "| distance to the nearest observed voxel | band voxels | false-free | false-occupied |",
        "|---|---|---|---|",
    ]
    for r in rows:
        span = span_label(r["from_m"], r["to_m"])
        lines.append(
            f"| {span} m | {r['occupied'] + r['free']:,} | {cell(r['false_free'])} | "
            f"{cell(r['false_occupied'])} |"
        )
    return lines


def main() -> None:
    from scenesense_explore.predictor import Predictor, load_eval_data
    from scenesense_explore.predictor.metrics_eval import fid_kid_status

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--val", type=Path, required=True)
    parser.add_argument("--test", type=Path, required=True)
    parser.add_argument("--general", type=Path, nargs="*", default=[])
    parser.add_argument("--checkpoint", type=Path, default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--reuse-validation",
        action="store_true",
        help="take the choice from OUT/validation.json instead of searching again",
    )
    parser.add_argument("--out", type=Path, default=Path("experiments/results/predictor/scores"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    predictor = Predictor.load(args.checkpoint)
    if args.reuse_validation:
        record = json.loads((args.out / "validation.json").read_text())
    else:
        chosen, grid = choose_on_validation(predictor, load_eval_data(args.val), args.seed)
        record = {"chosen": chosen, "grid": grid}
        (args.out / "validation.json").write_text(json.dumps(record, indent=2))
    chosen = record["chosen"]
    k = chosen.get("k", K)
    calibrated = bool(chosen.get("calibrated", False))
    if "grid" in record:
        steps = tuple(sorted({r["steps"] for r in record["grid"]}))
        thresholds = tuple(sorted({r["threshold"] for r in record["grid"]}))
        searched = f"grid of steps {steps} x thresholds {thresholds} in `validation.json`"
    else:  # a choice made elsewhere (experiments/predictor_select.py), recorded by hand
        searched = f"chosen in `{record['selection']}`"
    lines = [
        "# Predictor scores against trivial rules",
        "",
        f"Chosen on validation ({args.val}): K = {k} samples, {chosen['steps']} sampler steps, "
        f"{'calibrated probability' if calibrated else 'vote'} >= "
        f"{chosen['threshold']} ({searched}). Test and generalisation sets scored once with "
        "that choice.",
        "",
    ]
    sets = {"test": args.test, **{p.name: p for p in args.general}}
    for name, folder in sets.items():
        data = load_eval_data(folder)
        result = score_set(
            predictor,
            data,
            chosen["steps"],
            chosen["threshold"],
            args.seed,
            k,
            calibrated,
            house=shard_houses(folder),
        )
        result["data"] = str(folder)
        (args.out / f"{name}.json").write_text(json.dumps(result, indent=2))
        lines += table(name, result)
    lines += [f"FID/KID: {fid_kid_status()}", ""]
    (args.out / "table.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
