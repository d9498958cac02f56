"""More samples against more sampler steps, on the validation split only: for each setting
K x steps of one checkpoint, the vote on the same frames (every n-th of the split, the same
seed), F1 on the unobserved part and the band's error rates at every vote level of that K, the
paired difference to the first setting at vote >= 0.5 with 95 % intervals over houses
(``predictor_paired``), and the in-loop call (4 windows of the split in one batch) timed in the
same run, so settings of equal cost can be compared.

    python experiments/predictor_samples.py --val runs/data/val --stride 2 \\
        --setting 4x6 --setting 6x4 --setting 8x3 --setting 8x6 \\
        --out experiments/results/predictor_v3/samples

writes ``samples.json``, ``samples.md`` and ``samples.png``. Each setting's call is timed right
after its scoring; ``--time-only`` instead times all settings in interleaved rounds (fairer on
a host whose speed drifts) and writes ``timing.json``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from predictor_paired import (
    GOAL_FALSE_FREE,
    GOAL_FALSE_OCCUPIED,
    against_first,
    level_counts,
    score_levels,
    shard_houses,
)
from predictor_paired import validation_parser as base_parser

WINDOWS = 4  # the speed budget's windows per call
TIMING_REPEATS = 5


def parse_setting(text: str) -> tuple[int, int]:
    """``KxSTEPS``, e.g. ``8x3``: samples per vote and DPM-Solver++ steps."""
    k, sep, steps = text.partition("x")
    if not (sep and k.isdigit() and steps.isdigit() and int(k) > 0 and int(steps) > 0):
        raise ValueError(f"a setting is KxSTEPS with positive integers, e.g. 8x3; got {text!r}")
    return int(k), int(steps)


def time_interleaved(
    predictor, windows: np.ndarray, settings: list[tuple[int, int]], rounds: int
) -> dict:
    """Median seconds of each setting's call (after one warm-up each), timed in ``rounds``
    rounds of every setting; one setting alone is timed right after its scoring."""
    for k, steps in settings:
        predictor.predict(windows, k=k, steps=steps, seed=0)
    times: dict[str, list[float]] = {f"{k}x{steps}": [] for k, steps in settings}
    for r in range(rounds):
        for k, steps in settings:
            t0 = time.perf_counter()
            predictor.predict(windows, k=k, steps=steps, seed=r + 1)
            times[f"{k}x{steps}"].append(time.perf_counter() - t0)
    return {name: round(float(np.median(t)), 4) for name, t in times.items()}


def markdown(result: dict) -> str:
    def interval(diff: dict | None) -> str:
        if not diff:
            return "-"
        d = diff["f1_unobserved"]
        return f"{d['delta']:+.3f} [{d['house_ci95'][0]:+.3f}, {d['house_ci95'][1]:+.3f}]"

    lines = [
        "# More samples K against more sampler steps (validation)",
        "",
        f"{result['frames']} validation frames of {result['houses']} houses, seed "
        f"{result['seed']}; time: one call of {WINDOWS} windows x K in one batch, median of "
        f"{TIMING_REPEATS}, same run. F1 differences to {result['against']} with 95 % intervals "
        "over houses, both at vote >= 0.5 and each at its best vote level (by F1).",
        "",
        "| K x steps | call (s) | at 0.5: F1 / band false-free / false-occupied / called "
        "free, occupied | F1 difference | best level: F1 / false-free / false-occupied | "
        "F1 difference |",
        "|---|---|---|---|---|---|",
    ]
    for name, row in result["settings"].items():
        at = next(r for r in row["thresholds"] if r["threshold"] == 0.5)
        best = row["best"]
        lines.append(
            f"| {name} | {row['call_s']:.3f} | {at['f1_unobserved']:.3f} / "
            f"{at['band_false_free']:.3f} / {at['band_false_occupied']:.3f} / "
            f"{at['band_free_occupied']:.3f} | {interval(result['differences'].get(name))} | "
            f"{best['threshold']:.3f}: {best['f1_unobserved']:.3f} / "
            f"{best['band_false_free']:.3f} / {best['band_false_occupied']:.3f} | "
            f"{interval(result['differences_at_best'].get(name))} |"
        )
    lines += ["", "Every vote level as the threshold (F1 / band false-free / false-occupied):", ""]
    for name, row in result["settings"].items():
        cells = [
            f"{r['threshold']:.2f}: {r['f1_unobserved']:.3f} / {r['band_false_free']:.3f} / "
            f"{r['band_false_occupied']:.3f}"
            for r in row["thresholds"]
        ]
        lines.append(f"- {name}: " + "; ".join(cells))
    return "\n".join(lines) + "\n"


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    for i, (name, row) in enumerate(result["settings"].items()):
        at = next(r for r in row["thresholds"] if r["threshold"] == 0.5)
        color = f"C{i}"
        left.scatter(row["call_s"], row["best"]["f1_unobserved"], color=color)
        left.scatter(row["call_s"], at["f1_unobserved"], facecolors="none", edgecolors=color)
        left.annotate(
            name,
            (row["call_s"], row["best"]["f1_unobserved"]),
            xytext=(4, 4),
            textcoords="offset points",
        )
        ff = [r["band_false_free"] for r in row["thresholds"]]
        fo = [r["band_false_occupied"] for r in row["thresholds"]]
        right.plot(fo, ff, marker="o", color=color, label=name)
    left.set(
        xlabel=f"one call, {WINDOWS} windows x K (s)",
        ylabel="F1, unobserved (filled: best vote level; open: 0.5)",
    )
    right.axvspan(
        0,
        GOAL_FALSE_OCCUPIED,
        ymax=GOAL_FALSE_FREE / 0.6,
        color="tab:green",
        alpha=0.15,
        label="issue's goal",
    )
    right.set(
        xlabel="band false-occupied",
        ylabel="band false-free",
        xlim=(0, 0.6),
        ylim=(0, 0.6),
        title="every vote level as the threshold",
    )
    right.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    from scenesense_explore.predictor import Predictor, load_eval_data
    from scenesense_explore.predictor.evaluation import EvalData, predict_votes

    parser = base_parser(__doc__.splitlines()[0])
    parser.add_argument("--stride", type=int, default=2, help="score every n-th frame")
    parser.add_argument("--setting", action="append", required=True, help="KxSTEPS, e.g. 8x3")
    parser.add_argument("--time-only", action="store_true", help="only time, interleaved")
    parser.add_argument("--rounds", type=int, default=12, help="rounds of --time-only")
    args = parser.parse_args()
    try:
        settings = [parse_setting(s) for s in args.setting]
    except ValueError as exc:
        parser.error(str(exc))
    predictor = Predictor.load(args.checkpoint)
    full = load_eval_data(args.val)
    gt, local_map = full.gt[:: args.stride], full.local_map[:: args.stride]
    house = shard_houses(args.val)[:: args.stride]
    data = EvalData(local_map, gt, None)
    windows = full.local_map[np.linspace(0, len(full.gt) - 1, WINDOWS).astype(int)]
    if args.time_only:
        timing = time_interleaved(predictor, windows, settings, args.rounds)
        args.out.mkdir(parents=True, exist_ok=True)
        record = {"windows": WINDOWS, "rounds": args.rounds, "call_s": timing}
        (args.out / "timing.json").write_text(json.dumps(record, indent=2))
        print(json.dumps(record))
        return
    rows, at_half, at_best = {}, {}, {}
    for k, steps in settings:
        name = f"{k}x{steps}"
        votes = predict_votes(predictor, data, k=k, steps=steps, seed=args.seed)
        counts = level_counts(votes, gt, local_map, k)
        del votes
        thresholds = score_levels(counts, len(gt))
        best = max(thresholds, key=lambda r: r["f1_unobserved"])
        at_half[name] = counts[0.5]
        at_best[name] = counts[best["threshold"]]
        rows[name] = {
            "k": k,
            "steps": steps,
            "call_s": time_interleaved(predictor, windows, [(k, steps)], TIMING_REPEATS)[name],
            "thresholds": thresholds,
            "best": best,
        }
    result = {
        "val": str(args.val),
        "stride": args.stride,
        "frames": len(gt),
        "houses": len(np.unique(house)),
        "seed": args.seed,
        "checkpoint": str(args.checkpoint or "the shipped default"),
        "precision": predictor.config.precision,
        "settings": rows,
        **against_first(at_half, at_best, house),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "samples.json").write_text(json.dumps(result, indent=2))
    text = markdown(result)
    (args.out / "samples.md").write_text(text)
    plot(result, args.out / "samples.png")
    print(text)


if __name__ == "__main__":
    main()
