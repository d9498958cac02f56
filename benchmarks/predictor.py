"""Latency of one full prediction (inpainting, 40x40x23): the shipped model (its own K samples
and steps) vs the paper preset (K = 4), and the planner's in-loop call (4 windows x K in one
batch), and the calibration that turns that call's votes into the planner's probabilities.

The shipped model is timed end to end through ``Predictor.predict``, for one window and for
the four windows the planner predicts per call (with its calibration, in alternation with the
anchor) (the budget: at most 0.5 s on 2 threads), in
its own number format and in both float32 and bfloat16 (through the sampling loop alone: the
copy with bfloat16 weights run through frozen graphs, as ``Predictor`` runs it on the CPU,
against the same copy run eagerly, and that against autocast over the float32 weights); the
unconditional ``lean`` preset at 6 steps (the model shipped before ``lean-map``) is timed the
same way beside it. The paper preset (conditional, DDPM, 30 steps, guidance 3: a batch of 2K
per step) runs with random weights (latency does not depend on them) and is timed as its
encoder plus 30 x one guided denoising step, measured with the same sampling loop.
"""

from __future__ import annotations

import json
import time

import numpy as np
import torch

from scenesense_explore.predictor import GRID_SHAPE, Predictor, preset
from scenesense_explore.predictor.encoder import subsample_points
from scenesense_explore.predictor.model import to_model_layout
from scenesense_explore.predictor.sampling import sample_occupancy

BUDGET_S = 0.5  # issue 15: one in-loop call (4 windows x K) on this 2-core CPU
K = 4  # the paper preset's and the anchor's samples per prediction
WINDOWS = 4  # the budget's windows per call (the planner's default, PredictionConfig, is 3)


def local_map(seed: int = 0) -> np.ndarray:
    """A plausible partial map: about half unknown, the rest mostly free."""
    rng = np.random.default_rng(seed)
    return rng.choice(np.array([-1, 0, 1], np.int8), size=GRID_SHAPE, p=[0.5, 0.4, 0.1])


def point_cloud(n: int = 20_000, seed: int = 0) -> np.ndarray:
    """Random crop-frame xyz + rgb points."""
    scale = np.array([4.0, 4.0, 2.3, 1.0, 1.0, 1.0], np.float32)
    return (np.random.default_rng(seed).random((n, 6)) * scale).astype(np.float32)


def time_predict(
    predictor: Predictor,
    repeats: int,
    rgbd: np.ndarray | None = None,
    windows: int = 1,
    precision: str | None = None,
) -> float:
    """Median seconds of a full prediction (the checkpoint's K samples) of ``windows`` maps in
    one batch (after two warm-up calls); ``precision`` as in ``Predictor.predict`` (default:
    the checkpoint's)."""
    m = local_map() if windows == 1 else np.stack([local_map(i) for i in range(windows)])
    if rgbd is not None and windows > 1:
        rgbd = np.stack([rgbd] * windows)
    for i in range(2):
        predictor.predict(m, rgbd=rgbd, seed=i, precision=precision)
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        predictor.predict(m, rgbd=rgbd, seed=i, precision=precision)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def time_denoiser(predictor: Predictor, denoiser, precision: str, repeats: int) -> float:
    """Median seconds of the sampling loop alone on ``WINDOWS`` maps x K (after two
    warm-up runs), through ``denoiser``: ``Predictor.denoiser``'s frozen bfloat16 copy, that
    copy run eagerly, or autocast over the float32 weights, the way bfloat16 ran first."""
    maps = np.stack([local_map(i) for i in range(WINDOWS)])
    observed = torch.from_numpy(np.ascontiguousarray(to_model_layout(maps)))
    config = predictor.config
    observed = observed.repeat_interleave(config.samples, dim=0)
    times = []
    for i in range(repeats + 2):
        t0 = time.perf_counter()
        sample_occupancy(
            denoiser,
            observed,
            sampler=config.sampler,
            steps=config.steps,
            generator=torch.Generator().manual_seed(i),
            precision=precision,
        )
        times.append(time.perf_counter() - t0)
    return float(np.median(times[2:]))


def time_in_loop_call(shipped: Predictor, anchor: Predictor, repeats: int) -> dict[str, float]:
    """Median seconds of the planner's in-loop call, ``WINDOWS`` maps in one batch: the shipped
    model's prediction (its own K samples), the calibration that turns its votes into the
    planner's probabilities (``Predictor.probability``; 0 without one) and the two together,
    against the anchor's prediction, measured in alternation (after two warm-up rounds) so
    that the machine's drifts fall on both alike."""
    maps = np.stack([local_map(i) for i in range(WINDOWS)])
    observed = maps != -1
    rows = []
    for i in range(repeats + 2):
        t0 = time.perf_counter()
        vote = shipped.predict(maps, seed=i).vote
        t1 = time.perf_counter()
        shipped.probability(vote, observed)
        t2 = time.perf_counter()
        anchor.predict(maps, seed=i)
        rows.append((t1 - t0, t2 - t1, t2 - t0, time.perf_counter() - t2))
    network, calibration, calibrated, anchored = np.median(rows[2:], axis=0)
    return {
        "network": float(network),
        "calibration": float(calibration),
        "calibrated": float(calibrated),
        "anchor": float(anchored),
    }


def time_paper(timed_steps: int = 2) -> dict:
    """Paper preset: encoder seconds, seconds per guided step, and the 30-step total."""
    predictor = Predictor.from_config(preset("paper"), seed=0, device="cpu")
    config = predictor.config
    model, generator = predictor.model, torch.Generator().manual_seed(0)
    cloud = subsample_points(point_cloud(), config.encoder.num_points, np.random.default_rng(0))
    points = torch.from_numpy(cloud[None])
    observed = torch.from_numpy(np.ascontiguousarray(to_model_layout(local_map())))[None]
    observed = observed.repeat(K, 1, 1, 1)
    with torch.inference_mode():
        tokens = model.encode(points).repeat(K, 1, 1)  # warm-up
        t0 = time.perf_counter()
        tokens = model.encode(points).repeat(K, 1, 1)
        encode_s = time.perf_counter() - t0

    def run(steps: int) -> float:
        t0 = time.perf_counter()
        sample_occupancy(
            model,
            observed,
            sampler="ddpm",
            steps=steps,
            generator=generator,
            tokens=tokens,
            guidance=config.guidance,
        )
        return time.perf_counter() - t0

    run(1)  # warm-up
    step_s = run(timed_steps) / timed_steps
    return {
        "paper_params": predictor.num_parameters,
        "paper_encoder_s": round(encode_s, 3),
        "paper_step_s": round(step_s, 3),
        "paper_steps": config.steps,
        "paper_k4_s": round(encode_s + config.steps * step_s, 2),
    }


def main(repeats: int = 10) -> dict:
    lean = Predictor.load(device="cpu")  # the shipped model
    default_s = time_predict(lean, repeats)
    before = Predictor.from_config(preset("lean"), seed=0, device="cpu")
    in_loop = time_in_loop_call(lean, before, 2 * repeats)
    windows_s, calibration_s = in_loop["network"], in_loop["calibration"]
    before_windows_s = in_loop["anchor"]
    # the same model in both number formats (the shipped config names one of them)
    windows_fp32_s = time_predict(lean, repeats, windows=WINDOWS, precision="float32")
    windows_bf16_s = time_predict(lean, repeats, windows=WINDOWS, precision="bfloat16")
    frozen = lean.denoiser("bfloat16")
    frozen_s = time_denoiser(lean, frozen, "bfloat16", repeats)
    cast_s = time_denoiser(lean, frozen.denoiser, "bfloat16", repeats)
    autocast_s = time_denoiser(lean, lean.model, "bfloat16", repeats)
    # Also on one thread: when other processes share the two cores, torch's spinning worker
    # threads can slow small ops down by 10x or more, and one thread is then the robust choice.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    one_thread_s = time_predict(lean, repeats)
    torch.set_num_threads(threads)
    lean_cond = Predictor.from_config(preset("lean", conditioning=True), seed=0, device="cpu")
    lean_cond_s = time_predict(lean_cond, max(3, repeats // 3), rgbd=point_cloud())
    paper = time_paper()
    result = {
        "benchmark": "predictor",
        "default_s": round(default_s, 3),
        "paper_k4_s": paper["paper_k4_s"],
        "speedup": round(paper["paper_k4_s"] / default_s, 1),
        "four_windows_s": round(windows_s, 3),
        "lean_6_steps_four_windows_k4_s": round(before_windows_s, 3),
        "four_windows_ratio_to_lean_6_steps": round(windows_s / before_windows_s, 2),
        "four_windows_float32_s": round(windows_fp32_s, 3),
        "four_windows_bfloat16_s": round(windows_bf16_s, 3),
        "bfloat16_speedup": round(windows_fp32_s / windows_bf16_s, 2),
        "four_windows_loop_bfloat16_frozen_s": round(frozen_s, 3),
        "frozen_speedup": round(cast_s / frozen_s, 2),
        "four_windows_loop_bfloat16_cast_s": round(cast_s, 3),
        "four_windows_loop_bfloat16_autocast_s": round(autocast_s, 3),
        "cast_speedup_over_autocast": round(autocast_s / cast_s, 2),
        "four_windows_calibration_s": round(calibration_s, 3),
        "calibration": type(lean.calibration).__name__ if lean.calibration else None,
        "four_windows_calibrated_s": round(in_loop["calibrated"], 3),
        "four_windows_calibrated_ratio_to_lean_6_steps": round(
            in_loop["calibrated"] / before_windows_s, 2
        ),
        "default_precision": lean.config.precision,
        "budget_s": BUDGET_S,
        "within_budget": windows_s <= BUDGET_S,
        "default_preset": lean.config.name,
        "default_sampler": lean.config.sampler,
        "default_steps": lean.config.steps,
        "default_samples": lean.config.samples,
        "default_params": lean.num_parameters,
        "default_step_ms": round(1000 * default_s / lean.config.steps, 1),
        "default_1thread_s": round(one_thread_s, 3),
        "lean_conditional_k4_s": round(lean_cond_s, 3),
        **{k: v for k, v in paper.items() if k != "paper_k4_s"},
        "torch_threads": torch.get_num_threads(),
    }
    print(
        f"shipped {lean.config.name} ({lean.config.sampler}, {lean.config.steps} steps, "
        f"{lean.num_parameters / 1e6:.2f} M params): {default_s:.3f} s for K = "
        f"{lean.config.samples}, {one_thread_s:.3f} s on one thread; {WINDOWS} windows x K = "
        f"{lean.config.samples}: {windows_s:.3f} s (budget {BUDGET_S} s; lean at 6 steps, "
        f"K = {K}: {before_windows_s:.3f} s); its calibration "
        f"({result['calibration']}) adds {calibration_s:.3f} s: "
        f"{result['four_windows_calibrated_ratio_to_lean_6_steps']}x the anchor"
    )
    print(
        f"sampling loop, {WINDOWS} windows: bfloat16 weights through frozen graphs "
        f"{frozen_s:.3f} s, the same copy eagerly {cast_s:.3f} s "
        f"({result['frozen_speedup']}x), autocast over float32 {autocast_s:.3f} s"
    )
    print(f"lean + RGB-D conditioning (guidance {lean_cond.config.guidance}): {lean_cond_s:.3f} s")
    print(
        f"paper preset ({paper['paper_params'] / 1e6:.1f} M params): "
        f"{paper['paper_step_s']:.2f} s per guided step x {paper['paper_steps']} "
        f"+ {paper['paper_encoder_s']:.2f} s encoder = {paper['paper_k4_s']:.1f} s; "
        f"lean default is {result['speedup']}x faster"
    )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
