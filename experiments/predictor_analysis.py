"""Where a predictor's errors lie, on the validation split only: the band's false-free and
false-occupied rates by distance to the nearest observed voxel, and what a soft vote (the mean
of the K samples' continuous final values instead of the share of them above 0) would change
in F1 and calibration. Reads no test data, so it can run after the test split was scored.

    python experiments/predictor_analysis.py --val runs/data/val --stride 2 \\
        --out experiments/results/predictor_v3/analysis

writes ``analysis.json``, ``analysis.md`` and ``analysis.png``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from predictor_paired import shard_houses, validation_parser
from predictor_scores import distance_table

K = 4
THRESHOLDS = (0.3, 0.4, 0.5, 0.6, 0.7)
SOFT_BINS = 10  # reliability of the soft vote in tenths


def sample_votes(predictor, local_maps: np.ndarray, seed: int, batch: int = 8):
    """Hard votes (share of the K samples > 0) and soft votes (mean of (x + 1) / 2) of every
    map, with the same seeds as ``evaluation.predict_votes``."""
    import torch
    from tqdm.auto import tqdm

    from scenesense_explore.predictor.model import from_model_layout, to_model_layout
    from scenesense_explore.predictor.sampling import sample_occupancy

    hard = np.empty(local_maps.shape, np.float32)
    soft = np.empty(local_maps.shape, np.float32)
    for start in tqdm(range(0, len(local_maps), batch), desc="predict"):
        maps = local_maps[start : start + batch]
        observed = torch.from_numpy(np.ascontiguousarray(to_model_layout(maps)))
        x = sample_occupancy(
            predictor.denoiser(),
            observed.repeat_interleave(K, dim=0),
            sampler=predictor.config.sampler,
            steps=predictor.config.steps,
            generator=torch.Generator().manual_seed(seed + start),
        )
        x = from_model_layout(x.numpy()).reshape(len(maps), K, *maps.shape[1:])
        hard[start : start + len(maps)] = (x > 0).mean(axis=1)
        soft[start : start + len(maps)] = ((x.clip(-1, 1) + 1) / 2).mean(axis=1)
    return hard, soft


def soft_reliability(soft: np.ndarray, gt: np.ndarray, local_map: np.ndarray) -> list[dict]:
    """Share truly occupied of the band's unknown voxels per tenth of the soft vote."""
    from scenesense_explore.predictor.scores import band_unknown

    values, truth = band_unknown(soft, gt, local_map)
    level = np.minimum((values * SOFT_BINS).astype(int), SOFT_BINS - 1)
    rows = []
    for i in range(SOFT_BINS):
        sel = level == i
        share = float(truth[sel].mean()) if sel.any() else None
        rows.append({"from": i / SOFT_BINS, "voxels": int(sel.sum()), "occupied_share": share})
    return rows


def calibration_by_distance(hard: np.ndarray, gt: np.ndarray, local_map: np.ndarray) -> list:
    """Share truly occupied per (distance bin, vote level) in the band's unknown voxels: would
    a calibration that also knows the distance to what was seen help?"""
    from scenesense_explore.predictor.config import VOXEL_SIZE_M
    from scenesense_explore.predictor.scores import calibration, distance_bins, distance_spans

    bins = distance_bins(local_map, VOXEL_SIZE_M)
    return [
        {"from_m": lo, "to_m": hi, **level}
        for i, (lo, hi) in enumerate(distance_spans())
        for level in calibration(hard, gt, local_map, K, where=bins == i)
    ]


def planner_summary(pred: np.ndarray, gt: np.ndarray, local_map: np.ndarray) -> dict:
    """F1 on the unobserved part and the band's false-free and false-occupied rates."""
    from scenesense_explore.predictor.scores import all_scores

    scores = all_scores(pred, gt, local_map)
    return {
        "f1_unobserved": scores["f1_unobserved"],
        "band_false_free": scores["band"]["false_free"],
        "band_false_occupied": scores["band"]["false_occupied"],
    }


def distance_aware_decision(
    hard: np.ndarray, gt: np.ndarray, local_map: np.ndarray, house: np.ndarray
) -> dict:
    """Would reading the distance help a planner? Two-fold over houses: a
    :class:`DistanceCalibration` is fitted on one half of the houses and a voxel of the other
    half is called occupied where its calibrated probability is >= 0.5. Scored on all frames
    against plain vote >= 0.5."""
    from scenesense_explore.mapping import UNKNOWN
    from scenesense_explore.predictor.calibration import DistanceCalibration

    observed = local_map != UNKNOWN
    pred = hard >= 0.5
    fold = np.isin(house, np.unique(house)[::2])
    for fit in (fold, ~fold):
        table = DistanceCalibration.fit(hard[fit], gt[fit], local_map[fit], K)
        pred[~fit] = table.apply(hard[~fit], observed[~fit]) >= 0.5

    return {
        "vote_0.5": planner_summary(hard >= 0.5, gt, local_map),
        "distance_aware": planner_summary(pred, gt, local_map),
    }


def analyse(predictor, data, seed: int, house: np.ndarray) -> dict:
    from scenesense_explore.predictor.config import VOXEL_SIZE_M
    from scenesense_explore.predictor.scores import (
        band_errors_by_distance,
        calibration,
    )

    hard, soft = sample_votes(predictor, data.local_map, seed)

    def summary(votes: np.ndarray, threshold: float) -> dict:
        return {
            "threshold": threshold,
            **planner_summary(votes >= threshold, data.gt, data.local_map),
        }

    return {
        "frames": len(data.gt),
        "steps": predictor.config.steps,
        "precision": predictor.config.precision,
        "by_distance": band_errors_by_distance(hard >= 0.5, data.gt, data.local_map, VOXEL_SIZE_M),
        "hard": [summary(hard, t) for t in THRESHOLDS],
        "soft": [summary(soft, t) for t in THRESHOLDS],
        "hard_calibration": calibration(hard, data.gt, data.local_map, K),
        "soft_calibration": soft_reliability(soft, data.gt, data.local_map),
        "calibration_by_distance": calibration_by_distance(hard, data.gt, data.local_map),
        "distance_aware_decision": distance_aware_decision(hard, data.gt, data.local_map, house),
    }


def markdown(result: dict, title: str) -> str:
    from scenesense_explore.predictor.scores import span_label

    lines = [
        f"# {title}",
        "",
        f"{result['frames']} validation frames, K = {K}, {result['steps']} steps in "
        f"{result['precision']}. The band's unknown voxels at vote >= 0.5, by distance to the "
        "nearest voxel the map observed:",
        "",
        *distance_table(result["by_distance"]),
        "",
        "Hard vote (share of samples occupied) against soft vote (mean of the samples' "
        "continuous values), F1 on the unobserved part / band false-free / band "
        "false-occupied:",
        "",
        "| threshold | hard | soft |",
        "|---|---|---|",
    ]
    for h, s in zip(result["hard"], result["soft"], strict=True):

        def cell(row: dict) -> str:
            return (
                f"{row['f1_unobserved']:.3f} / {row['band_false_free']:.3f} / "
                f"{row['band_false_occupied']:.3f}"
            )

        lines.append(f"| {h['threshold']:.1f} | {cell(h)} | {cell(s)} |")
    lines += [
        "",
        "Soft-vote reliability (share truly occupied per tenth): "
        + ", ".join(
            f"{r['from']:.1f}: {r['occupied_share']:.2f} ({r['voxels']:,})"
            for r in result["soft_calibration"]
            if r["occupied_share"] is not None
        )
        + ".",
        "",
        "Share truly occupied per vote level and distance to the nearest observed voxel "
        "(voxels in brackets):",
        "",
        "| distance | " + " | ".join(f"vote {v / K:.2f}" for v in range(K + 1)) + " |",
        "|---|" + "---|" * (K + 1),
    ]
    by_distance = result["calibration_by_distance"]
    for start in range(0, len(by_distance), K + 1):
        row = by_distance[start : start + K + 1]
        span = span_label(row[0]["from_m"], row[0]["to_m"]) + " m"
        cells = [
            "-" if r["occupied_share"] is None else f"{r['occupied_share']:.2f} ({r['voxels']:,})"
            for r in row
        ]
        lines.append(f"| {span} | " + " | ".join(cells) + " |")
    decision = result["distance_aware_decision"]
    lines += [
        "",
        "Calling a voxel occupied where the distance calibration (one vote table per distance "
        "bin, fitted on half of the houses, applied to the other half, both ways) gives >= 0.5, "
        "against vote >= 0.5: "
        + "; ".join(
            f"{name}: F1 {d['f1_unobserved']:.3f}, band false-free {d['band_false_free']:.3f}, "
            f"false-occupied {d['band_false_occupied']:.3f}"
            for name, d in decision.items()
        )
        + ".",
        "",
    ]
    return "\n".join(lines)


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from scenesense_explore.predictor.scores import span_label

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8))
    rows = result["by_distance"]
    labels = [
        span_label(r["from_m"], r["to_m"]) + f"\n{(r['occupied'] + r['free']) / 1e3:.0f}k voxels"
        for r in rows
    ]
    x = np.arange(len(rows))
    left.bar(x - 0.2, [r["false_free"] or 0 for r in rows], 0.4, label="false-free")
    left.bar(x + 0.2, [r["false_occupied"] or 0 for r in rows], 0.4, label="false-occupied")
    left.axhline(0.15, color="C0", ls=":", lw=1)
    left.axhline(0.10, color="C1", ls=":", lw=1)
    left.set_xticks(x, labels)
    left.set(xlabel="distance to the nearest observed voxel (m)", ylabel="rate", ylim=(0, 1))
    left.set_title("band errors at vote >= 0.5 (goals dotted)", fontsize=10)
    left.legend(loc="upper left")
    hard = [c for c in result["hard_calibration"] if c["occupied_share"] is not None]
    soft = [c for c in result["soft_calibration"] if c["occupied_share"] is not None]
    right.plot([0, 1], [0, 1], color="0.7", lw=1)
    right.plot([c["vote"] for c in hard], [c["occupied_share"] for c in hard], "o-", label="hard")
    right.plot(
        [c["from"] + 0.5 / SOFT_BINS for c in soft],
        [c["occupied_share"] for c in soft],
        "s-",
        label="soft",
    )
    right.set(xlabel="vote", ylabel="share truly occupied", xlim=(0, 1), ylim=(0, 1))
    right.set_title("reliability in the band's unknown voxels", fontsize=10)
    right.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    from scenesense_explore.predictor import Predictor, load_eval_data
    from scenesense_explore.predictor.evaluation import EvalData

    parser = validation_parser(__doc__.splitlines()[0])
    parser.add_argument("--stride", type=int, default=2, help="analyse every n-th frame")
    args = parser.parse_args()
    predictor = Predictor.load(args.checkpoint)
    full = load_eval_data(args.val)
    data = EvalData(full.local_map[:: args.stride], full.gt[:: args.stride], None)
    result = analyse(predictor, data, args.seed, shard_houses(args.val)[:: args.stride])
    checkpoint = str(args.checkpoint or "the shipped default")
    result.update(val=str(args.val), stride=args.stride, checkpoint=checkpoint)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "analysis.json").write_text(json.dumps(result, indent=2))
    text = markdown(result, "Where the predictor's errors lie (validation)")
    (args.out / "analysis.md").write_text(text)
    plot(result, args.out / "analysis.png")
    print(text)


if __name__ == "__main__":
    main()
