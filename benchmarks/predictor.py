"""Latency of one full prediction (inpainting, 40x40x23, K = 4): lean default vs paper preset.

Both run with random weights (latency does not depend on them) in the same process. The lean
default is timed end to end through ``Predictor.predict``; the paper preset (conditional, DDPM,
30 steps, guidance 3: a batch of 2K per step) is timed as its encoder plus 30 x one guided
denoising step, measured with the same sampling loop.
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

BUDGET_S = 0.5  # issue 6: one K = 4 prediction on this 2-core CPU
K = 4


def local_map(seed: int = 0) -> np.ndarray:
    """A plausible partial map: about half unknown, the rest mostly free."""
    rng = np.random.default_rng(seed)
    return rng.choice(np.array([-1, 0, 1], np.int8), size=GRID_SHAPE, p=[0.5, 0.4, 0.1])


def point_cloud(n: int = 20_000, seed: int = 0) -> np.ndarray:
    """Random crop-frame xyz + rgb points."""
    scale = np.array([4.0, 4.0, 2.3, 1.0, 1.0, 1.0], np.float32)
    return (np.random.default_rng(seed).random((n, 6)) * scale).astype(np.float32)


def time_predict(predictor: Predictor, repeats: int, rgbd: np.ndarray | None = None) -> float:
    """Median seconds of a full K = 4 prediction (after two warm-up calls)."""
    m = local_map()
    for i in range(2):
        predictor.predict(m, rgbd=rgbd, k=K, seed=i)
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        predictor.predict(m, rgbd=rgbd, k=K, seed=i)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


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
    lean = Predictor.from_config(preset("lean"), seed=0, device="cpu")
    default_s = time_predict(lean, repeats)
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
        "default_k4_s": round(default_s, 3),
        "paper_k4_s": paper["paper_k4_s"],
        "speedup": round(paper["paper_k4_s"] / default_s, 1),
        "budget_s": BUDGET_S,
        "within_budget": default_s <= BUDGET_S,
        "default_preset": lean.config.name,
        "default_sampler": lean.config.sampler,
        "default_steps": lean.config.steps,
        "default_params": lean.num_parameters,
        "default_step_ms": round(1000 * default_s / lean.config.steps, 1),
        "default_k4_1thread_s": round(one_thread_s, 3),
        "lean_conditional_k4_s": round(lean_cond_s, 3),
        **{k: v for k, v in paper.items() if k != "paper_k4_s"},
        "torch_threads": torch.get_num_threads(),
    }
    print(
        f"lean default ({lean.config.sampler}, {lean.config.steps} steps, "
        f"{lean.num_parameters / 1e6:.2f} M params): {default_s:.3f} s for K = {K} "
        f"(budget {BUDGET_S} s); {one_thread_s:.3f} s on one thread"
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
