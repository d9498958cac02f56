"""A sweep's report: ``report.md`` with means and 95 % bootstrap intervals per method and
condition (latency model; robot and sensor in a sweep with those axes), paired differences
against each method's reference, plots, and ``summary.json``."""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from scenesense_explore.metrics import (
    BUDGET_TIMES_S,
    COMPLETION_LEVEL,
    COVERAGE_LEVELS,
    bootstrap_mean_ci,
    budget_keys,
    paired_difference_ci,
)
from scenesense_explore.runners.sweep import SweepConfig, job_condition, load_results, row_key

EVENT_FIGURES = ("stops", "stop_time_s", "pauses", "pause_time_s", "collisions")
# collisions as the field reports them: the collision-free share of episodes (the mean of
# collision_free), the speed at the onset of contacts, and the closest approach
SAFETY_FIGURES = ("collision_free", "impact_speed_max_mps", "min_clearance_m")
REPORT_FIGURES = (*EVENT_FIGURES, *SAFETY_FIGURES, "path_length_m", "planning_ms_median")
SUMMARY_KEYS = ("time_to_80_s", "time_to_90_s", *EVENT_FIGURES)
RATIO_FIGURES = ("time_to_90_s", "stop_time_s")  # also given as ratios against the reference
REACHED_FIGURE = "time_to_90_s"  # also compared over the pairs where some method reached it
# coverage after a budget (both traces) and the area under coverage over time: also ratios
# against the reference, where higher is better (for RATIO_FIGURES lower is)
HIGHER_IS_BETTER = re.compile(r"(area_)?coverage_(at_\w+|auc)")
# read from a row's coverage traces (sampled each simulated second), not from its metrics
TRACE_FIGURE = re.compile(r"(?P<trace>(area_)?coverage)_at_(?P<t>\d+)s")


def episode_value(row: Mapping, key: str, time_limit_s: float) -> float:
    """One episode's figure. A coverage level never reached counts at the time limit;
    ``coverage_at_<t>s`` and ``area_coverage_at_<t>s`` read the row's trace (its last value
    once the episode ended); a coverage budget the episode did not measure is nan."""
    trace_figure = TRACE_FIGURE.fullmatch(key)
    if trace_figure:
        trace, t = row.get(trace_figure["trace"]), int(trace_figure["t"])
        return float(trace[min(t, len(trace) - 1)]) if trace else float("nan")
    # wall-clock figures live in the row's timing (older rows kept them with the metrics)
    timing, metrics = row.get("timing", {}), row["metrics"]
    if key not in timing and key not in metrics:
        return float("nan")  # a figure this row's code version did not record
    value = timing[key] if key in timing else metrics[key]
    if value is None:
        return float(time_limit_s) if "time_to_" in key else float("nan")
    return float(value)


def levels_for(config: SweepConfig) -> tuple[float, ...]:
    """The coverage levels a sweep is timed to: 99 % only where its episodes run on to it."""
    completion = (COMPLETION_LEVEL,) if config.coverage_target >= COMPLETION_LEVEL else ()
    return (*COVERAGE_LEVELS, *completion)


def figures_for(config: SweepConfig) -> tuple[str, ...]:
    """Per trace (3-D coverage, then the 2-D floor area most exploration papers report):
    times to each level, coverage after each budget (fixed times within the limit, path
    lengths, per 100 m² of reachable floor) and the area under coverage over time; then the
    episode figures."""
    levels = tuple(f"time_to_{int(level * 100)}_s" for level in levels_for(config))
    out: list[str] = []
    for prefix, trace in (("", "coverage"), ("area_", "area_coverage")):
        out += [f"{prefix}{key}" for key in levels]
        out += [f"{trace}_at_{t}s" for t in BUDGET_TIMES_S if t <= config.time_limit_s]
        out += [key for key in budget_keys(trace) if not TRACE_FIGURE.fullmatch(key)]
        out.append(f"{trace}_auc")
    return (*out, "reachable_floor_m2", *REPORT_FIGURES)


def summarise(config: SweepConfig, rows: Sequence[Mapping], condition: str) -> dict:
    """Per method under one condition (a latency model, and the robot and sensor of a sweep
    that has those axes; ``job_condition``): episodes, failures, mean and 95 % interval of
    every figure, episodes not reaching each level, and paired differences (same house and
    seed) against the method's reference."""
    figures = figures_for(config)
    ours = [r for r in rows if job_condition(r["job"]) == condition]
    job = next(j for j in config.jobs() if job_condition(j) == condition)
    by_method: dict[str, dict[tuple, Mapping]] = {m.name: {} for m in config.methods}
    failed = dict.fromkeys(by_method, 0)
    for r in ours:
        name = r["job"]["name"]
        if r["error"] is not None:
            failed[name] += 1
        else:
            by_method[name][row_key(r)[:2]] = r
    limit = config.time_limit_s
    # (house, seed) pairs where some method reached 90 %: an episode no method finishes
    # counts at the limit for every method and pulls every ratio towards 1
    finished = {
        key
        for episodes in by_method.values()
        for key, r in episodes.items()
        if r["metrics"].get(REACHED_FIGURE) is not None
    }
    out: dict = {
        "condition": condition,
        "latency_model": job["latency_model"],
        "robot": job.get("robot", {}).get("name", "default"),
        "sensor": job.get("sensor", {}).get("name", "default"),
        "reference": config.reference_method,
        "time_limit_s": limit,
        "episodes": len(ours),
        "failed": sum(failed.values()),
        "methods": {},
    }
    for name, episodes in by_method.items():
        stats: dict = {"episodes": len(episodes), "failed": failed[name], "ci95": {}}
        for key in figures:
            x = np.array([episode_value(r, key, limit) for r in episodes.values()], float)
            x = x[np.isfinite(x)]
            if len(x) == 0:
                stats[key], stats["ci95"][key] = None, None
                continue
            mu, lo, hi = bootstrap_mean_ci(x)
            stats[key], stats["ci95"][key] = mu, [lo, hi]
        for key in (k for k in figures if "time_to_" in k):
            recorded = [r["metrics"] for r in episodes.values() if key in r["metrics"]]
            reached = [m[key] is not None for m in recorded]
            prefix = "area_" if key.startswith("area_") else ""
            level = key.removeprefix("area_").split("_")[2]
            stats[f"{prefix}not_reaching_{level}"] = int(len(reached) - sum(reached))
        reference = config.reference_of(name)
        if reference != name:
            stats["vs_reference"] = _paired(by_method[reference], episodes, figures, limit)
            stats["vs_reference"]["method"] = reference
            kept = {k: r for k, r in episodes.items() if k in finished}
            where = _paired(by_method[reference], kept, (REACHED_FIGURE,), limit)
            stats["vs_reference"][f"{REACHED_FIGURE}_where_reached"] = {
                "pairs": where["pairs"],
                **(where[REACHED_FIGURE] or {}),
            }
        out["methods"][name] = stats
    return out


def _paired(reference: Mapping, method: Mapping, figures: Sequence[str], limit: float) -> dict:
    """Paired differences method - reference, and ratios method / reference with the
    direction that is better (``ratio_direction``)."""
    from scenesense_explore.metrics import paired_ratio_ci

    shared = sorted(set(reference) & set(method))
    out: dict = {"pairs": len(shared)}
    for key in figures:
        new = np.array([episode_value(method[k], key, limit) for k in shared], float)
        old = np.array([episode_value(reference[k], key, limit) for k in shared], float)
        keep = np.isfinite(new) & np.isfinite(old)
        if not keep.any():
            out[key] = None
            continue
        d, lo, hi = paired_difference_ci(new[keep], old[keep])
        out[key] = {"difference": d, "ci95": [lo, hi]}
        better = ratio_direction(key)
        if better is not None:
            r, rlo, rhi = paired_ratio_ci(new[keep], old[keep])
            out[key].update(ratio=r, ratio_ci95=[rlo, rhi], better=better)
    return out


def ratio_direction(key: str) -> str | None:
    """Which ratio against the reference is better, "lower" or "higher", for the figures
    also given as ratios (None for the others)."""
    if key in RATIO_FIGURES:
        return "lower"
    return "higher" if HIGHER_IS_BETTER.fullmatch(key) else None


def write_report(folder: str | Path, out: str | Path | None = None) -> list[Path]:
    """Write ``report.md``, ``summary.json`` and ``summary_<condition>.json`` per condition
    (the latency model, or robot_sensor_latency in a sweep with those axes) and the plots
    for the sweep in ``folder``; returns the paths written."""
    folder = Path(folder)
    out = Path(out) if out is not None else folder
    out.mkdir(parents=True, exist_ok=True)
    config, rows = load_results(folder)
    if not rows:
        raise ValueError(f"{folder} has no finished episodes yet: run the sweep first")
    written, lines = [], [f"# Sweep report: {folder.name}", ""]
    lines += _preamble(config, rows)
    done = {job_condition(r["job"]) for r in rows}
    waiting = [c for c in config.conditions() if c not in done]
    for i, condition in enumerate(c for c in config.conditions() if c in done):
        summary = summarise(config, rows, condition)
        path = out / f"summary_{condition}.json"
        path.write_text(json.dumps(summary, indent=2))
        written.append(path)
        if i == 0:
            (out / "summary.json").write_text(json.dumps(summary, indent=2))
            written.append(out / "summary.json")
        plots = write_plots(config, rows, summary, out)
        written += plots
        lines += _latency_section(config, summary, [p.name for p in plots])
    if waiting:  # a sweep still running or interrupted: no summaries or plots for these
        lines += [
            "## Conditions without finished episodes",
            "",
            ", ".join(f"`{c}`" for c in waiting),
            "",
        ]
    failures = [r for r in rows if r["error"] is not None]
    if failures:
        lines += ["## Failed episodes", "", "| house | seed | method | condition | error |"]
        lines += ["|---|---|---|---|---|"]
        for r in failures:
            house, seed, name, latency = row_key(r)
            lines.append(f"| {house} | {seed} | {name} | {latency} | `{r['error'][:120]}` |")
        lines.append("")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return [out / "report.md", *written]


def _preamble(config: SweepConfig, rows: Sequence[Mapping]) -> list[str]:
    versions = sorted({json.dumps(r.get("code_version"), sort_keys=True) for r in rows})
    expected = len(config.jobs())
    return [
        f"{len(rows)} of {expected} episodes finished, "
        f"{sum(r['error'] is not None for r in rows)} failed; {len(config.houses)} houses x "
        f"{len(config.seeds)} seeds; time limit {config.time_limit_s:g} s; code "
        + ", ".join(f"`{v}`" for v in versions)
        + ".",
        "",
        "Means with 95 % percentile-bootstrap intervals over episodes. A coverage level never "
        "reached counts at the time limit (the count of such episodes is given); coverage "
        "after a budget an episode did not use up is its final coverage, and `*_per_100m2` "
        "budgets scale with the reachable floor. Paired differences resample (house, seed) "
        "pairs shared with the reference.",
        "",
    ]


def _cell(value, interval, digits: int = 3) -> str:
    if value is None:
        return "-"
    return f"{value:.{digits}g} [{interval[0]:.{digits}g}, {interval[1]:.{digits}g}]"


def _section_title(summary: Mapping) -> str:
    if summary["condition"] == summary["latency_model"]:
        return f"## Latency model `{summary['latency_model']}`"
    return (
        f"## Robot `{summary['robot']}`, sensor `{summary['sensor']}`, latency model "
        f"`{summary['latency_model']}`"
    )


def _latency_section(config: SweepConfig, summary: Mapping, plots: Sequence[str]) -> list[str]:
    """Figures as rows and methods as columns, then the paired differences likewise."""
    figures = figures_for(config)
    methods = summary["methods"]
    names = list(methods)
    lines = [
        _section_title(summary),
        "",
        "| figure | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
        "| episodes (failed) | "
        + " | ".join(f"{s['episodes']} ({s['failed']})" for s in methods.values())
        + " |",
    ]
    lines += [
        f"| not reaching {level} % {what} | "
        + " | ".join(str(s[f"{prefix}not_reaching_{level}"]) for s in methods.values())
        + " |"
        for prefix, what in (("", "coverage"), ("area_", "floor area"))
        for level in (int(level * 100) for level in levels_for(config))
    ]
    lines += [
        f"| {key} | " + " | ".join(_cell(s[key], s["ci95"][key]) for s in methods.values()) + " |"
        for key in figures
    ]
    paired = {n: s["vs_reference"] for n, s in methods.items() if "vs_reference" in s}
    if paired:
        lines += [
            "",
            "Paired differences, method - reference (same house and seed), and ratios "
            "method / reference (lower is better for times, higher for coverage):",
            "",
            "| figure | " + " | ".join(f"{n} - {p['method']}" for n, p in paired.items()) + " |",
            "|---|" + "---|" * len(paired),
            "| pairs | " + " | ".join(str(p["pairs"]) for p in paired.values()) + " |",
        ]
        for key in figures:
            cells = [
                _cell(p[key]["difference"], p[key]["ci95"]) if p[key] else "-"
                for p in paired.values()
            ]
            lines.append(f"| {key} | " + " | ".join(cells) + " |")
        higher = [key for key in figures if ratio_direction(key) == "higher"]
        for key in (*RATIO_FIGURES, *higher):
            cells = [
                _cell(p[key]["ratio"], p[key]["ratio_ci95"]) if p[key] else "-"
                for p in paired.values()
            ]
            better = ratio_direction(key)
            lines.append(f"| ratio {key} ({better} is better) | " + " | ".join(cells) + " |")
        where = [p[f"{REACHED_FIGURE}_where_reached"] for p in paired.values()]
        cells = [
            f"{_cell(w['ratio'], w['ratio_ci95'])} ({w['pairs']} pairs)" if "ratio" in w else "-"
            for w in where
        ]
        lines.append(
            f"| ratio {REACHED_FIGURE} where some method reached 90 % | " + " | ".join(cells) + " |"
        )
    lines.append("")
    lines += [f"![{p}]({p})" for p in plots]
    lines.append("")
    return lines


# ---------------------------------------------------------------------- plots
def write_plots(
    config: SweepConfig, rows: Sequence[Mapping], summary: Mapping, out: Path
) -> list[Path]:
    """Coverage over time, events per method and time to 90 % per house (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    latency = summary["condition"]
    ours = [r for r in rows if job_condition(r["job"]) == latency and r["error"] is None]
    names = [m.name for m in config.methods]
    colors = {n: plt.cm.tab10(i % 10) for i, n in enumerate(names)}
    paths = []

    traces = {"coverage": "3-D coverage", "area_coverage": "2-D floor area explored"}
    for key, what in traces.items():
        if not any(r.get(key) for r in ours):
            continue  # rows from code that did not record this trace
        fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
        t = np.arange(int(config.time_limit_s) + 1)
        for name in names:
            runs = [r[key] for r in ours if r["job"]["name"] == name and r.get(key)]
            if not runs:
                continue
            curves = np.array(
                [np.pad(c, (0, max(0, len(t) - len(c))), mode="edge")[: len(t)] for c in runs]
            )
            mu, lo, hi = mean_band(curves)
            ax.plot(t, 100 * mu, color=colors[name], label=f"{name} ({len(runs)})")
            ax.fill_between(t, 100 * lo, 100 * hi, color=colors[name], alpha=0.18, lw=0)
        ax.set(
            xlabel="simulated time (s)",
            ylabel=f"{what} (%)",
            ylim=(0, 100),
            title=f"{what} over time ({latency}): mean, band = 95 % interval",
        )
        ax.title.set_fontsize(10)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="lower right", fontsize=8)
        fig.tight_layout()
        paths.append(_save(fig, out / f"{key}_{latency}.png"))

    panels = ("stops", "pauses", "collisions")
    fig, axes = plt.subplots(1, len(panels), figsize=(3.4 * len(panels), 3.6), dpi=110)
    for ax, key in zip(axes, panels, strict=True):
        stats = [summary["methods"][n] for n in names]
        means = [s[key] if s[key] is not None else 0.0 for s in stats]
        err = np.array(
            [
                [m - s["ci95"][key][0], s["ci95"][key][1] - m] if s[key] is not None else [0, 0]
                for m, s in zip(means, stats, strict=True)
            ]
        ).T
        ax.bar(range(len(names)), means, yerr=err, color=[colors[n] for n in names], capsize=3)
        ax.set_xticks(range(len(names)), names, rotation=35, ha="right", fontsize=8)
        ax.set_title(f"{key} per episode")
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"Means with 95 % intervals ({latency})", fontsize=10)
    fig.tight_layout()
    paths.append(_save(fig, out / f"events_{latency}.png"))

    fig, ax = plt.subplots(figsize=(max(6, 0.7 * len(config.houses) + 2), 4), dpi=110)
    houses = list(config.houses)
    width = 0.8 / max(1, len(names))
    for i, name in enumerate(names):
        for j, house in enumerate(houses):
            eps = [r for r in ours if r["job"]["name"] == name and r["job"]["house"] == house]
            if not eps:
                continue
            values = [episode_value(r, "time_to_90_s", config.time_limit_s) for r in eps]
            reached = [r["metrics"]["time_to_90_s"] is not None for r in eps]
            x = j - 0.4 + width * (i + 0.5)
            ax.scatter(
                [x] * len(values),
                values,
                s=18,
                facecolors=[colors[name] if ok else "none" for ok in reached],
                edgecolors=colors[name],
                label=name if j == 0 else None,
            )
    ax.axhline(config.time_limit_s, color="grey", ls=":", lw=0.8)
    ax.set_xticks(range(len(houses)), [str(h) for h in houses], fontsize=8)
    ax.set(
        xlabel="house",
        ylabel="time to 90 % (s)",
        title=f"Time to 90 % per house and seed ({latency}); hollow: not reached (at the limit)",
    )
    ax.title.set_fontsize(9)
    ax.grid(axis="y", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:  # no rows yet under this latency model
        ax.legend(fontsize=7, ncol=min(4, len(names)))
    fig.tight_layout()
    paths.append(_save(fig, out / f"time_to_90_by_house_{latency}.png"))
    paths.append(_speed_against_safety(summary, names, colors, out))
    return paths


def _speed_against_safety(summary: Mapping, names: Sequence[str], colors: Mapping, out: Path):
    """Time to 90 % against collisions per episode, one point per method (95 % intervals
    both ways): where each method sits between fast and safe under one condition."""
    import matplotlib.pyplot as plt

    condition = summary["condition"]
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=110)
    for name in names:
        s = summary["methods"][name]
        x, y = s.get("collisions"), s.get(REACHED_FIGURE)
        if x is None or y is None:
            continue
        (xlo, xhi), (ylo, yhi) = s["ci95"]["collisions"], s["ci95"][REACHED_FIGURE]
        ax.errorbar(
            x,
            y,
            xerr=[[x - xlo], [xhi - x]],
            yerr=[[y - ylo], [yhi - y]],
            fmt="o",
            color=colors[name],
            capsize=3,
            label=f"{name} ({s['episodes']})",
        )
    ax.set(
        xlabel="collisions per episode",
        ylabel="time to 90 % (s; unreached at the limit)",
        title=f"Speed against safety ({condition}): means, 95 % intervals",
    )
    ax.title.set_fontsize(10)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, out / f"speed_safety_{condition}.png")


def mean_band(curves: np.ndarray, n_boot: int = 2000, seed: int = 0) -> tuple[np.ndarray, ...]:
    """(mean, low, high) over the rows of ``curves`` (episodes x time), with a 95 %
    percentile-bootstrap interval of the mean at every time."""
    curves = np.asarray(curves, float)
    idx = np.random.default_rng(seed).integers(0, len(curves), size=(n_boot, len(curves)))
    means = np.stack([curves[row].mean(axis=0) for row in idx])
    lo, hi = np.percentile(means, [2.5, 97.5], axis=0)
    return curves.mean(axis=0), lo, hi


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(path)
    plt.close(fig)
    return path
