"""With and without prediction: every method of a TOML config on the same houses and seeds,
then a report with means, 95 % bootstrap intervals, paired ratios against the better baseline,
a coverage-over-time plot and ``summary.json``.

    python experiments/headline.py experiments/headline.toml --out experiments/results/headline

Episodes run one process each and are appended to ``episodes.jsonl`` as they finish, so an
interrupted run resumes (see ``episodes.py``). Fixed latencies make episodes deterministic, so
they run in parallel.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tomllib
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from episodes import MOTION_FIGURES, TIME_FIGURES, figure, run_jobs

FIGURES = (
    *TIME_FIGURES,
    "coverage_at_60s",
    "coverage_at_120s",
    *MOTION_FIGURES,
    "path_length_m",
    "planning_ms_median",
    "prediction_ms_median",
)
SUMMARY_KEYS = (
    "time_to_80_s",
    "time_to_90_s",
    "stops",
    "stop_time_s",
    "pauses",
    "pause_time_s",
    "collisions",
)
GOAL = {"time_to_90_s": 0.8, "stop_time_s": 0.5}  # the ratios the project aims at


def jobs_for(
    config: dict, split: str, houses: int, seeds: int, methods: list[str], latency_kind: str
) -> list[dict]:
    """Every (house, seed, method) job. ``latency_kind`` ``fixed`` charges the config's
    planning and prediction medians; ``zero`` and ``measured`` apply to both."""
    from scenesense_explore.houses import seeds_for

    ep, latency = config["episodes"], config["latency"]
    planning = {"kind": latency_kind, "fixed_s": latency["planning_fixed_s"]}
    # prediction latency: the episode's kind, with the prediction median when fixed
    predicting = (
        {"fixed_latency_s": latency["prediction_fixed_s"]}
        if latency_kind == "fixed"
        else {"latency": {"kind": latency_kind}}
    )
    jobs = []
    for house in seeds_for(split, houses):
        for seed in range(seeds):
            for name in methods:
                spec = method_spec(config, name)
                prediction = (
                    {} if spec.get("baseline") else {**predicting, **spec.get("prediction", {})}
                )
                jobs.append(
                    {
                        "name": name,
                        "house": house,
                        "seed": seed,
                        "method": spec.get("method", name),
                        "loop": ep.get("loop", {}),
                        "latency": planning,
                        "planner_settings": {"ompl": config["ompl"], **spec.get("settings", {})},
                        "prediction": prediction,
                        "time_limit_s": ep["time_limit_s"],
                    }
                )
    return jobs


def method_spec(config: dict, name: str) -> dict:
    """A ``[[methods]]`` entry: ``name``, optionally ``method`` (the registered preset, default
    the name), ``settings`` (planner), ``prediction`` and ``baseline``."""
    for spec in config["methods"]:
        if spec["name"] == name:
            return spec
    raise SystemExit(f"method {name!r} is not in the config")


def is_baseline(config: dict, name: str) -> bool:
    return bool(method_spec(config, name).get("baseline"))


def value(row: dict, key: str) -> float:
    return figure(row, key)


def pairs(rows: list[dict], method: str) -> dict[tuple, dict]:
    return {
        (r["job"]["house"], r["job"]["seed"]): r
        for r in rows
        if r["job"]["name"] == method and r["metrics"]
    }


def report(
    config: dict, rows: list[dict], methods: list[str], out: Path, title: str, latency: str
) -> dict:
    from scenesense_explore.metrics import bootstrap_mean_ci, paired_ratio_ci

    by_method = {m: pairs(rows, m) for m in methods}
    baselines = [m for m in methods if is_baseline(config, m)]
    reference = min(
        baselines, key=lambda m: np.mean([value(r, "time_to_90_s") for r in by_method[m].values()])
    )
    lines = [
        f"# {title}",
        "",
        f"Machine: {platform.machine()}, {platform.processor() or 'cpu'}, Python "
        f"{platform.python_version()}; {len(rows)} episodes, "
        f"{sum(r['metrics'] is None for r in rows)} failed. Latency {latency}"
        + (
            f": planning {config['latency']['planning_fixed_s']} s, prediction "
            f"{config['latency']['prediction_fixed_s']} s"
            if latency == "fixed"
            else ""
        )
        + f". OMPL {config['ompl']}.",
        "",
        f"Reference baseline (lower mean time to 90 %): **{reference}**. A level never reached "
        "counts at the time limit.",
        "",
        "| method | " + " | ".join(FIGURES) + " | not reaching 90 % |",
        "|---|" + "---|" * (len(FIGURES) + 1),
    ]
    summary: dict = {"reference": reference, "methods": {}}
    for m in methods:
        eps = list(by_method[m].values())
        cells = []
        for key in FIGURES:
            x = np.array([value(r, key) for r in eps], float)
            x = x[np.isfinite(x)]
            if len(x) == 0:
                cells.append("-")
                continue
            mu, lo, hi = bootstrap_mean_ci(x)
            cells.append(f"{mu:.3g} [{lo:.3g}, {hi:.3g}]")
        missing = sum(r["metrics"]["time_to_90_s"] is None for r in eps)
        lines.append(f"| {m} | " + " | ".join(cells) + f" | {missing} |")
        summary["methods"][m] = {
            **{k: float(np.mean([value(r, k) for r in eps])) for k in SUMMARY_KEYS},
            "episodes": len(eps),
            "episodes_not_reaching_90": missing,
        }
    lines += [
        "",
        f"## Paired ratios against {reference} (same house and seed), 95 % bootstrap intervals",
        "",
        "| method | time to 90 % | stop time | stops | collisions (difference) |",
        "|---|---|---|---|---|",
    ]
    ref = by_method[reference]
    for m in methods:
        if m == reference:
            continue
        keys = sorted(set(ref) & set(by_method[m]))
        cells = []
        for key in ("time_to_90_s", "stop_time_s", "stops"):
            new = np.array([value(by_method[m][k], key) for k in keys])
            old = np.array([value(ref[k], key) for k in keys])
            r, lo, hi = paired_ratio_ci(new, old)
            cells.append(f"{r:.3f} [{lo:.3f}, {hi:.3f}]")
            summary["methods"][m][f"{key}_ratio"] = [r, lo, hi]
        diff = sum(
            by_method[m][k]["metrics"]["collisions"] - ref[k]["metrics"]["collisions"] for k in keys
        )
        cells.append(f"{diff:+d}")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Goal: time to 90 % at most {GOAL['time_to_90_s']} x and stop time at most "
        f"{GOAL['stop_time_s']} x the reference, with no more collisions.",
    ]
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.md").write_text("\n".join(lines) + "\n")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    plot_coverage(by_method, out / "coverage.png", config["episodes"]["time_limit_s"])
    return summary


def plot_coverage(by_method: dict, path: Path, time_limit_s: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    t = np.arange(int(time_limit_s) + 1)
    for m, eps in by_method.items():
        if not eps:
            continue
        curves = np.array(
            [
                np.pad(r["coverage"], (0, max(0, len(t) - len(r["coverage"]))), mode="edge")[
                    : len(t)
                ]
                for r in eps.values()
            ]
        )
        mu = curves.mean(axis=0)
        lo, hi = np.percentile(curves, [25, 75], axis=0)
        ax.plot(t, mu, label=m)
        ax.fill_between(t, lo, hi, alpha=0.15)
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel("coverage")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title("Coverage over time: mean, band = interquartile range over episodes")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--split", default=None, help="override the config's house split")
    parser.add_argument("--houses", type=int, default=None)
    parser.add_argument("--seeds", type=int, default=None)
    parser.add_argument("--methods", nargs="+", default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--latency",
        choices=("fixed", "zero", "measured"),
        default="fixed",
        help="measured runs one episode at a time (its latencies are this machine's clock)",
    )
    args = parser.parse_args()
    config = tomllib.loads(args.config.read_text())
    ep = config["episodes"]
    split = args.split or ep["split"]
    methods = args.methods or [
        m["name"] for m in config["methods"] if split == "val" or not m.get("validation_only")
    ]
    houses, seeds = args.houses or ep["houses"], args.seeds or ep["seeds"]
    jobs = jobs_for(config, split, houses, seeds, methods, args.latency)
    workers = 1 if args.latency == "measured" else args.workers
    rows = run_jobs(jobs, args.out / "episodes.jsonl", workers, f"{split} episodes")
    title = f"With and without prediction ({split} houses, {args.latency} latency)"
    summary = report(config, rows, methods, args.out, title, args.latency)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
