"""One vote table against one per bin of distance to the observed voxels: which calibration
says the truth about the band's unknown voxels? Chosen on the validation split (two-fold over
its houses: fitted on one half, scored on the other, both ways), then the table fitted on all
of validation is scored on the held-out sets (``--heldout NAME=DIR``, scored once).

    python experiments/calibration_distance.py --val runs/data/val \\
        --heldout test=runs/data/test --heldout wide-thin-bare=runs/data/gen_wide_thin_bare \\
        --heldout offices=runs/data/gen_office \\
        --out experiments/results/predictor_v3/calibration

Scores: Brier, expected calibration error (ECE, tenths of probability), and the voxels a
planner calls free (probability below 0.1, 0.25, 0.5): their share and how many of them are
truly occupied. Writes ``calibration.json``, ``calibration.md`` and ``calibration.png``
(``--replot`` redraws the picture from an existing ``calibration.json``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from predictor_paired import shard_houses, validation_parser

K = 4
FREE_BELOW = (0.1, 0.25, 0.5)  # probabilities below which a planner may call a voxel free
METHODS = ("raw vote", "one table", "by distance")


def fit(name: str, votes: np.ndarray, gt: np.ndarray, local_map: np.ndarray):
    """The calibration ``name`` fitted on these frames (None: the raw vote)."""
    from scenesense_explore.predictor.calibration import DistanceCalibration, VoteCalibration
    from scenesense_explore.predictor.scores import calibration

    if name == "one table":
        return VoteCalibration.from_levels(calibration(votes, gt, local_map, K))
    if name == "by distance":
        return DistanceCalibration.fit(votes, gt, local_map, K)
    return None


def probabilities(calibrated, votes: np.ndarray, local_map: np.ndarray) -> np.ndarray:
    from scenesense_explore.mapping import UNKNOWN

    return votes if calibrated is None else calibrated.apply(votes, local_map != UNKNOWN)


def score(prob: np.ndarray, gt: np.ndarray, local_map: np.ndarray) -> dict:
    from scenesense_explore.predictor.scores import called_free, reliability

    return {
        **reliability(prob, gt, local_map),
        "called_free": [called_free(prob, gt, local_map, b) for b in FREE_BELOW],
    }


def two_fold(votes, gt, local_map, house: np.ndarray, seed: int) -> dict:
    """Each method fitted on half of the houses and scored on the other half, both ways; the
    probabilities of both halves are scored together."""
    houses = np.random.default_rng(seed).permutation(np.unique(house))
    folds = [np.isin(house, houses[: len(houses) // 2])]
    folds.append(~folds[0])
    out = {}
    for name in METHODS:
        prob = np.empty_like(votes)
        for fit_on, score_on in (folds, folds[::-1]):
            calibrated = fit(name, votes[fit_on], gt[fit_on], local_map[fit_on])
            prob[score_on] = probabilities(calibrated, votes[score_on], local_map[score_on])
        out[name] = score(prob, gt, local_map)
    return out


def cell(rows: dict, below: float) -> str:
    row = next(r for r in rows["called_free"] if r["below"] == below)
    if row["occupied_share"] is None:
        return "none"
    return f"{row['share_called_free']:.2f} / {row['occupied_share']:.3f}"


def markdown(result: dict) -> str:
    lines = [
        "# Vote calibration: one table against one per distance bin",
        "",
        f"K = {K}, the shipped model's steps and precision, seed {result['seed']}. Band voxels "
        "the map calls unknown. Brier score and expected calibration error (ECE, tenths); "
        "'free < p': the share of voxels with probability below p / the share of those "
        "truly occupied.",
        "",
    ]
    header = ["set", "calibration", "Brier", "ECE"] + [f"free < {b}" for b in FREE_BELOW]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for set_name, by_method in result["scores"].items():
        for name, rows in by_method.items():
            values = [f"{rows['brier']:.4f}", f"{rows['ece']:.4f}"]
            values += [cell(rows, b) for b in FREE_BELOW]
            lines.append(f"| {set_name} | {name} | " + " | ".join(values) + " |")
    return "\n".join(lines) + "\n"


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = list(result["scores"])
    fig, axes = plt.subplots(1, len(sets), figsize=(3.6 * len(sets), 3.6), squeeze=False)
    for ax, set_name in zip(axes[0], sets, strict=True):
        for name, rows in result["scores"][set_name].items():
            pts = rows["rows"]
            x = [r["mean_probability"] for r in pts]
            y = [r["occupied_share"] for r in pts]
            line = ax.plot(x, y, "-", lw=1, label=f"{name} (ECE {rows['ece']:.3f})")[0]
            # marker area by voxel count: a bin of a few hundred voxels barely shows
            share = np.array([r["voxels"] for r in pts]) / rows["voxels"]
            ax.scatter(x, y, s=4 + 400 * share, color=line.get_color(), zorder=3)
        ax.plot([0, 1], [0, 1], color="grey", lw=0.8, ls="--")
        ax.set(title=set_name, xlabel="predicted probability", xlim=(0, 1), ylim=(0, 1))
        ax.legend(fontsize=7, loc="upper left")
    axes[0][0].set_ylabel("share truly occupied")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    from scenesense_explore.predictor import Predictor, load_eval_data
    from scenesense_explore.predictor.evaluation import predict_votes

    parser = validation_parser(__doc__.splitlines()[0])
    parser.add_argument("--heldout", action="append", default=[], help="NAME=DIR (repeatable)")
    parser.add_argument("--replot", action="store_true", help="only redraw calibration.png")
    args = parser.parse_args()
    if args.replot:
        plot(json.loads((args.out / "calibration.json").read_text()), args.out / "calibration.png")
        return
    predictor = Predictor.load(args.checkpoint)

    def votes_of(folder: Path):
        data = load_eval_data(folder)
        return predict_votes(predictor, data, k=K, seed=args.seed), data

    votes, val = votes_of(args.val)
    house = shard_houses(args.val)
    scores = {"validation (two-fold)": two_fold(votes, val.gt, val.local_map, house, args.seed)}
    fitted = {name: fit(name, votes, val.gt, val.local_map) for name in METHODS}
    for item in args.heldout:
        set_name, folder = item.split("=", 1)
        held_votes, held = votes_of(Path(folder))
        scores[set_name] = {
            name: score(probabilities(c, held_votes, held.local_map), held.gt, held.local_map)
            for name, c in fitted.items()
        }
    result = {
        "val": str(args.val),
        "heldout": dict(item.split("=", 1) for item in args.heldout),
        "checkpoint": str(args.checkpoint or "the shipped default"),
        "seed": args.seed,
        "fitted_on_validation": {n: c.to_dict() for n, c in fitted.items() if c is not None},
        "scores": scores,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "calibration.json").write_text(json.dumps(result, indent=2))
    text = markdown(result)
    (args.out / "calibration.md").write_text(text)
    plot(result, args.out / "calibration.png")
    print(text)


if __name__ == "__main__":
    main()
