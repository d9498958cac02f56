"""Draw where prediction stops paying: scenesense's time to 90 % and stop time, as paired
ratios to optimistic with 95 % bootstrap intervals, against the prediction latency and
against the number of samples K. Reads the sweeps of
``experiments/prediction_latency.toml`` and ``experiments/prediction_samples.toml``:

    python experiments/prediction_curves.py experiments/results/prediction_latency \
        experiments/results/prediction_samples --out experiments/results/prediction_curves

writes ``curves.json`` and ``curves.png`` there.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

from scenesense_explore.metrics.stats import paired_ratio_ci
from scenesense_explore.runners.sweep import load_results

FIGURES = ("time_to_90_s", "stop_time_s")
REFERENCE = "optimistic"


def paired(rows: list[dict], name: str, latency: str, figure: str, limit: float) -> dict:
    """The paired ratio of ``name`` to the reference under one latency model."""

    def values(method: str) -> dict:
        out = {}
        for row in rows:
            job = row["job"]
            if job["name"] == method and job["latency_model"] == latency and row["metrics"]:
                value = row["metrics"].get(figure)
                out[(job["house"], job["seed"])] = limit if value is None else value
        return out

    new, old = values(name), values(REFERENCE)
    keys = sorted(set(new) & set(old))
    if not keys:
        return {"pairs": 0}
    ratio, lo, hi = paired_ratio_ci(
        np.array([new[k] for k in keys]), np.array([old[k] for k in keys])
    )
    return {"pairs": len(keys), "ratio": ratio, "ci95": [lo, hi]}


def latency_curve(folder: Path) -> list[dict]:
    config, rows = load_results(folder)
    points = []
    for model in config.latencies:
        seconds = model.prediction_s
        for figure in FIGURES:
            point = paired(rows, "scenesense-vote", model.name, figure, config.time_limit_s)
            points.append({"prediction_s": seconds, "k": 4, "figure": figure, **point})
    return points


def samples_curve(folder: Path, latency_folder: Path) -> list[dict]:
    """K = 1, 2, 8 from the samples sweep, K = 4 from the latency sweep at the same latency,
    on the samples sweep's houses and seeds only (so every K has the same pairs)."""
    config, rows = load_results(folder)
    if len(config.latencies) != 1:
        raise SystemExit(f"{folder}: a samples sweep has one latency model")
    (model,) = config.latencies
    episodes = {(house, seed) for house in config.houses for seed in config.seeds}
    _, k4_rows = load_results(latency_folder)
    k4_rows = [r for r in k4_rows if (r["job"]["house"], r["job"]["seed"]) in episodes]
    points = []
    for figure in FIGURES:
        point = paired(k4_rows, "scenesense-vote", model.name, figure, config.time_limit_s)
        points.append({"prediction_s": model.prediction_s, "k": 4, "figure": figure, **point})
    for method in config.methods:
        match = re.fullmatch(r"scenesense-k(\d+)", method.name)
        if match is None:
            continue
        for figure in FIGURES:
            point = paired(rows, method.name, model.name, figure, config.time_limit_s)
            k = int(match[1])
            points.append({"prediction_s": model.prediction_s, "k": k, "figure": figure, **point})
    return sorted(points, key=lambda p: (p["figure"], p["k"]))


def draw(latency: list[dict], samples: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(9, 6.5), sharey="row")
    for col, (points, key, label) in enumerate(
        [(latency, "prediction_s", "prediction latency (s)"), (samples, "k", "samples K")]
    ):
        for row, figure in enumerate(FIGURES):
            ax = axes[row, col]
            chosen = [p for p in points if p["figure"] == figure and p["pairs"]]
            x = np.array([p[key] for p in chosen], float)
            y = np.array([p["ratio"] for p in chosen])
            err = np.array(
                [[p["ratio"] - p["ci95"][0], p["ci95"][1] - p["ratio"]] for p in chosen]
            ).T
            ax.errorbar(x, y, yerr=err, marker="o", capsize=4)
            ax.axhline(1.0, color="grey", lw=1, ls="--")
            ax.set_xlabel(label)
            if key == "k":
                ax.set_xscale("log", base=2)
                ax.set_xticks(x, [str(int(v)) for v in x])
            if col == 0:
                ax.set_ylabel(f"{figure}: scenesense / optimistic")
    fig.suptitle("Prediction against the optimistic baseline (validation houses, receding horizon)")
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("latency", type=Path, help="results of prediction_latency.toml")
    parser.add_argument("samples", type=Path, help="results of prediction_samples.toml")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    latency = latency_curve(args.latency)
    samples = samples_curve(args.samples, args.latency)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "curves.json").write_text(
        json.dumps({"latency": latency, "samples": samples}, indent=2)
    )
    draw(latency, samples, args.out)
    print(json.dumps({"latency": latency, "samples": samples}))


if __name__ == "__main__":
    main()
