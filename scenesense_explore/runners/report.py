"""Writing episode results: metrics JSON, trajectory CSV, coverage plot, top-down picture."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np


def write_episode(result, out: Path) -> list[Path]:
    """Write ``metrics.json`` (the episode's figures: identical for the same seed under the
    zero or fixed latency models), ``timing.json`` (wall-clock planning times on this
    machine: planning and prediction), ``trajectory.csv``, ``coverage.png`` and ``run.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    wall = ("planning_ms", "prediction_ms")  # this machine's clock: not part of the episode
    metrics = {k: v for k, v in result.metrics.items() if not k.startswith(wall)}
    timing = {k: v for k, v in result.metrics.items() if k.startswith(wall)}
    metrics_path = out / "metrics.json"
    metrics_path.write_text(json.dumps(metrics, indent=2, sort_keys=True))
    timing_path = out / "timing.json"
    timing_path.write_text(json.dumps(timing, indent=2, sort_keys=True))
    traj = result.trajectory()
    traj_path = out / "trajectory.csv"
    with traj_path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["time_s", "x_m", "y_m", "yaw_rad", "coverage"])
        writer.writerows(np.round(traj, 5).tolist())
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=110)
    ax.plot(traj[:, 0], traj[:, 4] * 100, color="tab:blue")
    for level in (50, 80, 90):
        ax.axhline(level, color="grey", lw=0.5, ls=":")
    shades = (
        (result.recorder.stopped(), "tab:orange", "stopped (under 10 % of top speed, >= 0.3 s)"),
        (np.array(result.recorder.waiting, bool), "tab:red", "paused (waiting for a plan)"),
    )
    for mask, color, label in shades:
        if mask.any():
            ax.fill_between(
                traj[:, 0], 0, 100, where=mask, color=color, alpha=0.25, step="pre", label=label
            )
    if any(mask.any() for mask, _, _ in shades):
        ax.legend(loc="lower right", fontsize=8)
    m = result.metrics
    ax.set(
        xlabel="simulated time (s)",
        ylabel="coverage (%)",
        ylim=(0, 100),
        title=f"{m['house']}, {m['method']} ({m['loop']}): {m['coverage_final']:.1%}, "
        f"{m['stops']} stops ({m['stop_time_s']:.0f} s), {m['pauses']} pauses",
    )
    fig.tight_layout()
    coverage_path = out / "coverage.png"
    fig.savefig(coverage_path)
    plt.close(fig)
    picture_path = out / "run.png"
    plt.imsave(picture_path, result.env.render())
    return [metrics_path, timing_path, traj_path, coverage_path, picture_path]


def side_by_side(pictures: list[Path], titles: list[str], out: Path) -> Path:
    """Episode pictures next to each other, each under its title (one PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    images = [plt.imread(p) for p in pictures]
    aspect = max(im.shape[0] / im.shape[1] for im in images)
    width = 4.5
    fig, axes = plt.subplots(
        1, len(images), figsize=(width * len(images), width * aspect + 0.4), dpi=110
    )
    for ax, image, title in zip(np.atleast_1d(axes), images, titles, strict=True):
        ax.imshow(image)
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out
