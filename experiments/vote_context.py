"""Does the vote's neighbourhood make a better occupancy probability than the vote alone?
On the validation split only: the checkpoint's votes (its own K and steps) on every n-th frame,
and the context MLP of ``scenesense_explore.predictor.context`` (the vote's neighbourhood means,
distances to observed space, height, ...) fitted on half of the houses and scored on the other
half, both ways (cross-fitting, so no voxel is scored by a model that saw its house). Against
it, on the same held-out voxels: the raw vote levels and the per-distance vote tables
(``DistanceCalibration``, cross-fitted the same way). Reported: the band's false-free /
false-occupied rates and F1 on the unobserved part at every threshold, and whether any
threshold meets the issue's goal (false-free <= 0.15 and false-occupied <= 0.10).

    python experiments/vote_context.py --val runs/data/val --stride 2 \\
        --cache runs/vote_context/votes.npz --out experiments/results/predictor_v3/context

``--cache`` keeps the votes, so a rerun skips the prediction; ``--votes-only`` stops there
(the votes ``context_compare.py`` compares).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from predictor_paired import (
    GOAL_FALSE_FREE,
    GOAL_FALSE_OCCUPIED,
    frame_counts,
    paired_intervals,
    shard_houses,
)
from predictor_paired import validation_parser as base_parser

THRESHOLDS = np.round(np.arange(0.02, 0.99, 0.02), 2)


def curve(prob: np.ndarray, truth: np.ndarray, band: np.ndarray) -> list[dict]:
    """Band false-free / false-occupied and F1 (all unknown voxels) at every threshold."""
    rows = []
    for t in THRESHOLDS:
        pred = prob >= t - 1e-6
        tp, fp, fn = (pred & truth).sum(), (pred & ~truth).sum(), (~pred & truth).sum()
        bp, bt = pred[band], truth[band]
        rows.append(
            {
                "threshold": float(t),
                "f1_unobserved": round(float(2 * tp / (2 * tp + fp + fn)), 4),
                "band_false_free": round(float((~bp & bt).sum() / bt.sum()), 4),
                "band_false_occupied": round(float((bp & ~bt).sum() / (~bt).sum()), 4),
            }
        )
    return rows


def summary(rows: list[dict]) -> dict:
    """The best F1, and the lowest false-free with false-occupied within the goal."""
    best = max(rows, key=lambda r: r["f1_unobserved"])
    within = [r for r in rows if r["band_false_occupied"] <= GOAL_FALSE_OCCUPIED]
    lowest = min(within, key=lambda r: r["band_false_free"]) if within else None
    meets = [
        r["threshold"]
        for r in rows
        if r["band_false_free"] <= GOAL_FALSE_FREE
        and r["band_false_occupied"] <= GOAL_FALSE_OCCUPIED
    ]
    return {
        "best_f1": best,
        "lowest_false_free_within_fo_goal": lowest,
        "thresholds_meeting_goal": meets,
    }


def score_all(scores: dict, data, unknown: np.ndarray, band: np.ndarray) -> tuple:
    """Every named probability field's curve over the unknown voxels, its ``summary`` and its
    per-frame counts at its best-F1 threshold (for ``paired_intervals``)."""
    truth, band_u = data.gt[unknown], band[unknown]
    results = {name: curve(score[unknown], truth, band_u) for name, score in scores.items()}
    summaries = {name: summary(rows) for name, rows in results.items()}
    at_best = {
        name: frame_counts(
            score, data.gt, data.local_map, summaries[name]["best_f1"]["threshold"] - 1e-6
        )
        for name, score in scores.items()
    }
    return results, summaries, at_best


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    for name, rows in results.items():
        ax.plot(
            [r["band_false_occupied"] for r in rows],
            [r["band_false_free"] for r in rows],
            marker=".",
            label=name,
        )
    ax.axvspan(0, GOAL_FALSE_OCCUPIED, ymax=GOAL_FALSE_FREE / 0.6, color="tab:green", alpha=0.2)
    ax.set(
        xlabel="band false-occupied",
        ylabel="band false-free",
        xlim=(0, 0.6),
        ylim=(0, 0.6),
        title="held-out validation houses (cross-fitted)",
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def cross_fit_parser(description: str):
    """The options of a cross-fitted comparison on validation votes."""
    parser = base_parser(description)
    parser.add_argument("--stride", type=int, default=2, help="score every n-th frame")
    parser.add_argument("--cache", type=Path, default=None, help="npz of the votes")
    return parser


def cached_votes(path: Path, shape: tuple) -> np.ndarray:
    """The votes cached in ``path``, refused unless they cover frames of ``shape``."""
    if not path.is_file():
        raise SystemExit(f"no votes at {path}: make them with vote_context.py --cache")
    votes = np.load(path)["votes"]
    if votes.shape != shape:
        raise SystemExit(
            f"{path} holds votes of shape {votes.shape}, the frames are {shape}: another "
            "--stride or split made it"
        )
    return votes


def load_votes(args, data) -> np.ndarray:
    """The checkpoint's votes on ``data``, from ``--cache`` when it holds them."""
    from scenesense_explore.predictor import Predictor
    from scenesense_explore.predictor.evaluation import predict_votes

    if args.cache and args.cache.is_file():
        return cached_votes(args.cache, data.gt.shape)
    votes = predict_votes(Predictor.load(args.checkpoint), data, seed=args.seed)
    if args.cache:
        args.cache.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(args.cache, votes=votes)
    return votes


def validation_frames(args) -> tuple:
    """Every ``--stride``-th validation frame, its house, the unknown mask and the band mask;
    the held-out frames of each of two folds of alternate houses."""
    from scenesense_explore.mapping import UNKNOWN
    from scenesense_explore.predictor import load_eval_data
    from scenesense_explore.predictor.evaluation import EvalData
    from scenesense_explore.predictor.scores import BAND_LAYERS

    full = load_eval_data(args.val)
    data = EvalData(full.local_map[:: args.stride], full.gt[:: args.stride], None)
    house = shard_houses(args.val)[:: args.stride]
    unknown = data.local_map == UNKNOWN
    band = np.zeros_like(unknown)
    band[..., BAND_LAYERS] = True
    houses = np.unique(house)
    held_out = [np.isin(house, houses[0::2]), np.isin(house, houses[1::2])]
    return data, house, unknown, band, held_out


def validation_votes(args) -> tuple:
    """``validation_frames`` with the checkpoint's votes after the house:
    (data, house, votes, unknown, band, held_out)."""
    data, house, unknown, band, held_out = validation_frames(args)
    return data, house, load_votes(args, data), unknown, band, held_out


def cross_fitted(fit, vote: np.ndarray, data, unknown: np.ndarray, held_out: list) -> np.ndarray:
    """Every frame's probabilities from a calibration fitted on the other fold's houses:
    ``fit(votes, gt, local_map, fold)`` returns one (anything with ``apply``)."""
    out = np.empty(vote.shape, np.float32)
    for fold, test in enumerate(held_out):
        calibration = fit(vote[~test], data.gt[~test], data.local_map[~test], fold)
        out[test] = calibration.apply(vote[test], ~unknown[test])
    return out


def record_head(args, house: np.ndarray) -> dict:
    """The fields every cross-fitted record starts with: the split, the stride, the frames
    and the houses scored."""
    return {
        "val": str(args.val),
        "stride": args.stride,
        "frames": len(house),
        "houses": len(np.unique(house)),
    }


def context_fit(seed: int, voxels: int | None = None, hidden: int | None = None):
    """A ``cross_fitted`` fit: the context MLP, seeded by the fold, with ``voxels`` fitting
    voxels and ``hidden`` units (None: the shipped fit's)."""
    from scenesense_explore.predictor import ContextCalibration
    from scenesense_explore.predictor.context import FIT_VOXELS, HIDDEN

    voxels, hidden = voxels or FIT_VOXELS, hidden or HIDDEN

    def fit(vote: np.ndarray, gt: np.ndarray, local_map: np.ndarray, fold: int):
        return ContextCalibration.fit(
            vote, gt, local_map, seed=seed + fold, voxels=voxels, hidden=hidden
        )

    return fit


def main() -> None:
    from scenesense_explore.predictor import DistanceCalibration, Predictor
    from scenesense_explore.predictor.context import CONTEXT_FEATURES

    parser = cross_fit_parser(__doc__.splitlines()[0])
    parser.add_argument(
        "--votes-only", action="store_true", help="write --cache and stop (for context_compare)"
    )
    args = parser.parse_args()
    if args.votes_only and args.cache is None:
        raise SystemExit("--votes-only writes the votes to --cache: name one")
    data, house, votes, unknown, band, held_out = validation_votes(args)
    if args.votes_only:
        return
    k = Predictor.load(args.checkpoint).config.samples
    folds = (data, unknown, held_out)
    context = cross_fitted(context_fit(args.seed), votes, *folds)
    by_distance = cross_fitted(
        lambda vote, gt, local_map, fold: DistanceCalibration.fit(vote, gt, local_map, k),
        votes,
        *folds,
    )
    scores = {"vote": votes, "distance tables": by_distance, "context MLP": context}
    results, summaries, at_best = score_all(scores, data, unknown, band)
    record = {
        **record_head(args, house),
        "samples": k,
        "features": list(CONTEXT_FEATURES),
        "summary": summaries,
        "differences_at_best_vs_vote": {
            name: paired_intervals(at_best["vote"], at_best[name], house)
            for name in ("distance tables", "context MLP")
        },
        "curves": results,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "context.json").write_text(json.dumps(record, indent=2))
    plot(results, args.out / "context.png")
    print(json.dumps({k: record[k] for k in ("summary", "differences_at_best_vs_vote")}, indent=2))


if __name__ == "__main__":
    main()
