"""Paired comparison of predictor checkpoints on the validation split, with confidence
intervals: every checkpoint predicts the same frames with the same seeds (its own samples K
unless ``NAME=PATH@K`` says otherwise, its own steps and precision), is scored at every vote
level of its K and at 0.5, and the differences to the first one in F1 on the unobserved part
and in the band's false-free / false-occupied rates, at vote >= 0.5 and at each checkpoint's
best level by F1, get 95 % intervals from resampling whole houses (the split's shards) and
single frames, 2,000 times each.

    python experiments/predictor_paired.py --val runs/data/val --stride 2 \\
        --checkpoint v3=scenesense_explore/predictor/weights --checkpoint ft=runs/ft/model \\
        --out experiments/results/predictor_v3/finetune/paired.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

THRESHOLD = 0.5
GOAL_FALSE_FREE, GOAL_FALSE_OCCUPIED = 0.15, 0.10  # the band goal, at one threshold
RESAMPLES = 2000
COUNTS = ("tp", "fp", "fn", "band_tp", "band_fp", "band_fn", "band_tn")
# what pooled() returns; the last is the share truly occupied of the band's voxels called free
SCORES = ("f1_unobserved", "band_false_free", "band_false_occupied", "band_free_occupied")


def frame_counts(
    votes: np.ndarray, gt: np.ndarray, local_map: np.ndarray, threshold: float = THRESHOLD
) -> dict:
    """Per-frame confusion counts over the unknown voxels (whole crop and band), a voxel
    called occupied where its vote is >= ``threshold``."""
    from scenesense_explore.mapping import UNKNOWN
    from scenesense_explore.predictor.scores import BAND_LAYERS

    pred, unknown, axes = votes >= threshold, local_map == UNKNOWN, (1, 2, 3)
    band = (Ellipsis, BAND_LAYERS)
    bp, bg, bu = pred[band], gt[band], unknown[band]
    return {
        "tp": (pred & gt & unknown).sum(axes),
        "fp": (pred & ~gt & unknown).sum(axes),
        "fn": (~pred & gt & unknown).sum(axes),
        "band_tp": (bp & bg & bu).sum(axes),
        "band_fp": (bp & ~bg & bu).sum(axes),
        "band_fn": (~bp & bg & bu).sum(axes),
        "band_tn": (~bp & ~bg & bu).sum(axes),
    }


def level_counts(votes: np.ndarray, gt: np.ndarray, local_map: np.ndarray, k: int) -> dict:
    """Per-frame confusion counts with every vote level 1/K ... 1, and 0.5, as the threshold
    (keyed by the threshold rounded to 4 places)."""
    thresholds = {round(level / k, 4): level / k for level in range(1, k + 1)} | {0.5: 0.5}
    return {
        key: frame_counts(votes, gt, local_map, threshold=t - 1e-6)
        for key, t in sorted(thresholds.items())
    }


def score_levels(counts: dict, frames: int) -> list[dict]:
    """SCORES at every threshold of ``level_counts``."""
    rows = []
    for threshold, at in counts.items():
        values = pooled(at, np.arange(frames)).round(4).tolist()
        rows.append({"threshold": threshold, **dict(zip(SCORES, values, strict=True))})
    return rows


def pooled(counts: dict, idx: np.ndarray) -> np.ndarray:
    """The ``SCORES`` of the frames ``idx``."""
    tp, fp, fn, btp, bfp, bfn, btn = (counts[k][idx].sum() for k in COUNTS)
    return np.array(
        [2 * tp / (2 * tp + fp + fn), bfn / (btp + bfn), bfp / (bfp + btn), bfn / (bfn + btn)]
    )


def paired_intervals(base: dict, other: dict, house: np.ndarray, seed: int = 0) -> dict:
    """The difference other - base and its 95 % intervals over houses and over frames."""
    rng = np.random.default_rng(seed)
    n = len(house)
    groups = [np.flatnonzero(house == h) for h in np.unique(house)]
    by_frame, by_house = [], []
    for _ in range(RESAMPLES):
        idx = rng.integers(0, n, n)
        by_frame.append(pooled(other, idx) - pooled(base, idx))
        idx = np.concatenate([groups[i] for i in rng.integers(0, len(groups), len(groups))])
        by_house.append(pooled(other, idx) - pooled(base, idx))
    delta = pooled(other, np.arange(n)) - pooled(base, np.arange(n))
    out = {}
    for i, name in enumerate(SCORES):
        out[name] = {
            "delta": round(float(delta[i]), 4),
            "house_ci95": np.percentile([d[i] for d in by_house], [2.5, 97.5]).round(4).tolist(),
            "frame_ci95": np.percentile([d[i] for d in by_frame], [2.5, 97.5]).round(4).tolist(),
        }
    return out


def house_spread(counts: dict, house: np.ndarray, seed: int = 0) -> dict:
    """The ``SCORES`` of each house and of all frames, with 95 % intervals from resampling
    whole houses ``RESAMPLES`` times (how far another draw of houses could move them)."""
    rng = np.random.default_rng(seed)
    houses = np.unique(house)
    groups = [np.flatnonzero(house == h) for h in houses]
    draws = np.array(
        [
            pooled(
                counts,
                np.concatenate([groups[i] for i in rng.integers(0, len(groups), len(groups))]),
            )
            for _ in range(RESAMPLES)
        ]
    )
    low, high = np.percentile(draws, [2.5, 97.5], axis=0)
    return {
        "all": dict(
            zip(SCORES, pooled(counts, np.arange(len(house))).round(4).tolist(), strict=True)
        ),
        "house_ci95": {
            name: [round(float(lo), 4), round(float(hi), 4)]
            for name, lo, hi in zip(SCORES, low, high, strict=True)
        },
        "per_house": [
            {
                "house": int(h),
                "frames": len(idx),
                **dict(zip(SCORES, pooled(counts, idx).round(4).tolist(), strict=True)),
                **{key: int(counts[key][idx].sum()) for key in COUNTS},
            }
            for h, idx in zip(houses, groups, strict=True)
        ],
    }


def against_first(at_half: dict, at_best: dict, house: np.ndarray) -> dict:
    """The paired differences of every entry to the first, at vote >= 0.5 and at each one's
    best level (both dicts: name to ``frame_counts``, in the same order)."""
    names = list(at_half)
    return {
        "against": names[0],
        "differences": {
            n: paired_intervals(at_half[names[0]], at_half[n], house) for n in names[1:]
        },
        "differences_at_best": {
            n: paired_intervals(at_best[names[0]], at_best[n], house) for n in names[1:]
        },
    }


def validation_parser(description: str) -> argparse.ArgumentParser:
    """The options every single-checkpoint validation analysis takes: the split, the
    checkpoint (default: the shipped one), the seed and the output folder."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--val", type=Path, required=True)
    parser.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped one")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    return parser


def shard_houses(folder: Path) -> np.ndarray:
    """The house (shard index) of every frame of a datagen folder, in ``load_eval_data``'s
    order."""
    from scenesense_explore.predictor.data import read_shard, shard_paths

    shards = shard_paths(folder)
    return np.concatenate([np.full(len(read_shard(p)["gt"]), i) for i, p in enumerate(shards)])


def parse_checkpoint(item: str) -> tuple[str, str, int | None]:
    """``NAME=PATH`` or ``NAME=PATH@K``: the name, the checkpoint and the samples per vote
    (None: the checkpoint's own)."""
    name, sep, path = item.partition("=")
    if "@" not in path:
        if not (sep and name and path):
            raise ValueError(f"--checkpoint wants NAME=PATH[@K], got {item!r}")
        return name, path, None
    path, _, k = path.rpartition("@")
    if not (sep and name and path):
        raise ValueError(f"--checkpoint wants NAME=PATH[@K], got {item!r}")
    if not k.isdigit() or int(k) < 1:
        raise ValueError(f"samples K must be a positive integer, got {k!r} in {item!r}")
    return name, path, int(k)


def main() -> None:
    from scenesense_explore.predictor import Predictor, load_eval_data
    from scenesense_explore.predictor.evaluation import EvalData, predict_votes

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--val", type=Path, required=True)
    parser.add_argument("--checkpoint", action="append", required=True, help="NAME=PATH[@K]")
    parser.add_argument("--stride", type=int, default=2, help="score every n-th frame")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    if len(args.checkpoint) < 2:
        parser.error("give at least two --checkpoint NAME=PATH (the first is the reference)")
    full = load_eval_data(args.val)
    data = EvalData(full.local_map[:: args.stride], full.gt[:: args.stride], None)
    house = shard_houses(args.val)[:: args.stride]
    try:
        checkpoints = [parse_checkpoint(item) for item in args.checkpoint]
    except ValueError as exc:
        parser.error(str(exc))
    at_half, at_best, scores, levels, best, samples, steps = {}, {}, {}, {}, {}, {}, {}
    for name, path, k in checkpoints:
        predictor = Predictor.load(path)
        samples[name] = k or predictor.config.samples
        steps[name] = predictor.config.steps
        votes = predict_votes(predictor, data, k=samples[name], seed=args.seed)
        counts = level_counts(votes, data.gt, data.local_map, samples[name])
        del votes
        levels[name] = score_levels(counts, len(house))
        best[name] = max(levels[name], key=lambda r: r["f1_unobserved"])
        at_half[name], at_best[name] = counts[THRESHOLD], counts[best[name]["threshold"]]
        scores[name] = next(
            {s: r[s] for s in SCORES} for r in levels[name] if r["threshold"] == THRESHOLD
        )
    result = {
        "val": str(args.val),
        "stride": args.stride,
        "frames": len(house),
        "houses": len(np.unique(house)),
        "threshold": THRESHOLD,
        "checkpoints": {name: path for name, path, _ in checkpoints},
        "samples": samples,
        "steps": steps,
        "scores": scores,
        "best": best,
        "levels": levels,
        **against_first(at_half, at_best, house),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
