"""Pictures and tables of predictor evaluations and of the paper's ablations."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from scenesense_explore.predictor.data import shard_paths
from scenesense_explore.predictor.evaluation import evaluate_predictor, load_eval_data

SCORES = ("f1", "iou", "f1_unobserved", "iou_unobserved", "mmd")


def save_eval_plot(result: dict[str, Any], path: Path) -> Path:
    """Bars of model vs running map per score, and v_p / v_o along the trajectory."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4), dpi=110)
    x = np.arange(len(SCORES))
    for off, name, color in ((-0.2, "model", "tab:orange"), (0.2, "running_map", "tab:grey")):
        ax.bar(x + off, [result[name][s] or 0 for s in SCORES], 0.4, label=name, color=color)
    ax.set_xticks(x, SCORES, rotation=20)
    ax.set_title(f"{result['n_frames']} test frames (mmd: lower is better)")
    ax.legend()
    for name, color in (("model", "tab:orange"), ("running_map", "tab:grey")):
        series = [np.nan if v is None else v for v in result["vp_over_vo"][name]]
        bx.plot(series, color=color, label=name, lw=0.8)
    bx.set(xlabel="frame along the trajectories", ylabel="v_p / v_o", title="predicted / observed")
    bx.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def run_ablation(
    predictor,
    data_dir: Path,
    out: Path,
    house: str | None = None,
    max_samples: int = 48,
    seed: int = 0,
    unconditional=None,
) -> str:
    """The paper's ablations on one test house: denoising steps, guidance scale, conditioning
    on and off, inpainting on and off. Writes ``ablation.csv``, ``ablation.json`` and
    ``ablation.png``; returns a table.

    For a conditional ``predictor``, conditioning "off" is scored twice: the same net given no
    RGB-D (its learnt null tokens) and, when given, a separately trained ``unconditional``
    predictor (inpainting only), the paper's "no conditioning" model.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shard = Path(data_dir) / house if house else shard_paths(data_dir)[0]
    data = load_eval_data(shard, max_samples)
    rows = []

    def score(group: str, value: Any, model=predictor, **kw) -> None:
        r = evaluate_predictor(model, data, seed=seed, with_fid=False, progress=False, **kw)
        rows.append(
            {
                "ablation": group,
                "setting": str(value),
                **{s: r["model"][s] for s in SCORES},
                "seconds_per_map": r["seconds_per_map"],
            }
        )

    default_steps = predictor.sampling_settings()[1]
    for steps in sorted({2, 4, default_steps, 10, 20}):
        score("steps", steps, steps=steps)
    if predictor.conditional:
        for g in (0.0, 1.0, 3.0, 5.0):
            score("guidance", g, guidance=g)
        score("conditioning", "rgbd")
        score("conditioning", "no rgbd", use_rgbd=False)
        if unconditional is not None:
            score("conditioning", "uncond net", model=unconditional)
    score("inpainting", "on", inpaint=True)
    score("inpainting", "off", inpaint=False)
    out.mkdir(parents=True, exist_ok=True)
    with (out / "ablation.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    note = None
    if not predictor.conditional:
        note = (
            "the model is unconditional (inpainting only), so the guidance and "
            "conditioning ablations do not apply to it"
        )
    elif unconditional is not None:
        note = (
            f"'uncond net' is a separately trained unconditional model "
            f"({unconditional.config.name}, {unconditional.metadata.get('steps', '?')} "
            f"training steps)"
        )
    summary = {"house": shard.name, "frames": len(data.gt), "rows": rows, "note": note}
    (out / "ablation.json").write_text(json.dumps(summary, indent=2))
    groups = sorted({r["ablation"] for r in rows})
    fig, axes = plt.subplots(1, len(groups), figsize=(4 * len(groups), 3.5), dpi=110, squeeze=False)
    for ax, g in zip(axes[0], groups, strict=True):
        sub = [r for r in rows if r["ablation"] == g]
        ax.plot([r["setting"] for r in sub], [r["f1"] for r in sub], "o-", label="f1")
        ax.plot(
            [r["setting"] for r in sub],
            [r["f1_unobserved"] for r in sub],
            "s-",
            label="f1 unobserved",
        )
        ax.set(title=g, xlabel=g, ylim=(0, 1))
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "ablation.png")
    plt.close(fig)
    head = f"{'ablation':12s} {'setting':8s} " + " ".join(f"{s:>14s}" for s in SCORES)
    lines = [head] + [
        f"{r['ablation']:12s} {r['setting']:8s} " + " ".join(f"{r[s]:14.4f}" for s in SCORES)
        for r in rows
    ]
    if note:
        lines.append(f"note: {note}")
    return "\n".join(lines)
