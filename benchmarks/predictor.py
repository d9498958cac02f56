"""Latency of one full prediction (inpainting, 40x40x23): the shipped model (its own K samples
and steps) vs the paper preset (K = 4), and the planner's in-loop call (4 windows x K in one
batch), and the calibration that turns that call's votes into the planner's probabilities.

The shipped model is timed end to end through ``Predictor.predict``, for one window and for
the four windows the planner predicts per call (with its calibration, in alternation with the
anchor) (the budget: at most 0.5 s on 2 threads), in the number format and execution path the
predictor picks for this CPU (``Predictor.execution``: bfloat16 frozen graphs only where
bfloat16 is native) and in both float32 and bfloat16 (through the sampling loop alone: the
copy with bfloat16 weights run through frozen graphs, against the same copy run eagerly, and
that against autocast over the float32 weights); the unconditional ``lean`` preset at 6 steps
(the model shipped before ``lean-map``) is timed the same way beside it. The paper preset
(conditional, DDPM, 30 steps, guidance 3: a batch of 2K per step) runs with random weights
(latency does not depend on them) and is timed as its encoder plus 30 x one guided denoising
step, measured with the same sampling loop.

Every timed call gets fresh maps (and fresh noise). The default run is short (about two
minutes on a 2-core AVX-512 host): few repeats, each figure's repeats stopped after a few
seconds once three are in, the emulated bfloat16 figures left out where bfloat16 is not
native; ``--full`` runs the long version and ``--compare-paths``. Each figure is a median;
``spread`` holds [min, median, max] of its repeats. The last line is one JSON object with the
figures, the CPU's facts (``hardware.py``) and the execution path.

``--compare-paths`` (also in ``--full``) times the shipped network's denoiser, one step at the
in-loop batch (4 windows x K) and one whole 4-window call, through each execution path side by
side (bfloat16 frozen / eager, float32 eager NHWC / NCHW, float32 frozen graphs, and ONNX
Runtime when the ``onnx`` extra is installed), natively and again in a subprocess under the
AVX2 restriction (``ONEDNN_MAX_CPU_ISA=AVX2 MKL_ENABLE_INSTRUCTIONS=AVX2
ATEN_CPU_CAPABILITY=avx2``, 2 threads). ONNX Runtime picks its kernels from the CPU alone and
ignores those variables: its row under the restriction is not an AVX2 figure.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from scenesense_explore.predictor import GRID_SHAPE, Predictor, preset
from scenesense_explore.predictor.encoder import subsample_points
from scenesense_explore.predictor.hardware import cpu_facts
from scenesense_explore.predictor.model import to_model_layout
from scenesense_explore.predictor.sampling import sample_occupancy

BUDGET_S = 0.5  # the budget of one in-loop call (4 windows x K) on a 2-core CPU
K = 4  # the paper preset's and the anchor's samples per prediction
WINDOWS = 4  # the budget's windows per call (the planner's default, PredictionConfig, is 3)
# The AVX2 restriction of --compare-paths: how a fast host emulates the slow kind.
AVX2_ENV = {
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",
    "ATEN_CPU_CAPABILITY": "avx2",
}


@dataclass(frozen=True)
class Plan:
    """How long to time: ``repeats`` calls after ``warm`` untimed ones, stopped early once
    ``least`` are in and they took ``budget_s`` together (None: never early)."""

    repeats: int
    warm: int = 2
    least: int = 3
    budget_s: float | None = None

    def scaled(self, factor: float) -> Plan:
        """The same plan with ``factor`` times the repeats (at least ``least``)."""
        return Plan(
            max(self.least, round(self.repeats * factor)), self.warm, self.least, self.budget_s
        )


DEFAULT_PLAN = Plan(repeats=5, warm=2, least=3, budget_s=6.0)
FULL_PLAN = Plan(repeats=10, warm=2, least=3, budget_s=None)


def timed(call: Callable[[int], object], plan: Plan) -> list[float]:
    """Seconds of each timed ``call(i)``: ``i`` < 0 for the warm-ups, 0, 1, ... for the timed
    calls, so that each call can make fresh inputs from its ``i``."""
    for i in range(plan.warm):
        call(-1 - i)
    times: list[float] = []
    while len(times) < plan.repeats:
        t0 = time.perf_counter()
        call(len(times))
        times.append(time.perf_counter() - t0)
        if plan.budget_s is not None and len(times) >= plan.least and sum(times) > plan.budget_s:
            break
    return times


def spread(times: list[float] | np.ndarray, digits: int = 3) -> list[float]:
    """[min, median, max] of some seconds."""
    t = np.asarray(times, dtype=float)
    return [round(float(v), digits) for v in (t.min(), np.median(t), t.max())]


def local_map(seed: int = 0) -> np.ndarray:
    """A plausible partial map: about half unknown, the rest mostly free."""
    rng = np.random.default_rng(seed)
    return rng.choice(np.array([-1, 0, 1], np.int8), size=GRID_SHAPE, p=[0.5, 0.4, 0.1])


def fresh_maps(i: int, windows: int = WINDOWS) -> np.ndarray:
    """The ``windows`` maps of call ``i`` (warm-ups included): never the same twice."""
    return np.stack([local_map(1000 * (i + 10) + w) for w in range(windows)])


def point_cloud(n: int = 20_000, seed: int = 0) -> np.ndarray:
    """Random crop-frame xyz + rgb points."""
    scale = np.array([4.0, 4.0, 2.3, 1.0, 1.0, 1.0], np.float32)
    return (np.random.default_rng(seed).random((n, 6)) * scale).astype(np.float32)


def time_predict(
    predictor: Predictor,
    plan: Plan,
    rgbd: np.ndarray | None = None,
    windows: int = 1,
    precision: str | None = None,
) -> list[float]:
    """Seconds of full predictions (the checkpoint's K samples) of ``windows`` fresh maps in
    one batch; ``precision`` as in ``Predictor.predict`` (default: the predictor's)."""
    if rgbd is not None and windows > 1:
        rgbd = np.stack([rgbd] * windows)

    def call(i: int) -> None:
        maps = fresh_maps(i, windows)
        maps = maps[0] if windows == 1 else maps
        predictor.predict(maps, rgbd=rgbd, seed=i + 10, precision=precision)

    return timed(call, plan)


def time_denoiser(predictor: Predictor, denoiser, precision: str, plan: Plan) -> list[float]:
    """Seconds of the sampling loop alone on ``WINDOWS`` fresh maps x K, through
    ``denoiser``: ``Predictor.denoiser``'s frozen bfloat16 copy, that copy run eagerly, or
    autocast over the float32 weights, the way bfloat16 ran first."""
    config = predictor.config

    def call(i: int) -> None:
        observed = torch.from_numpy(np.ascontiguousarray(to_model_layout(fresh_maps(i))))
        sample_occupancy(
            denoiser,
            observed.repeat_interleave(config.samples, dim=0),
            sampler=config.sampler,
            steps=config.steps,
            generator=torch.Generator().manual_seed(i + 10),
            precision=precision,
        )

    return timed(call, plan)


def time_in_loop_call(shipped: Predictor, anchor: Predictor, plan: Plan) -> dict[str, list]:
    """Seconds of the planner's in-loop call, ``WINDOWS`` fresh maps in one batch: the shipped
    model's prediction (its own K samples), the calibration that turns its votes into the
    planner's probabilities (``Predictor.probability``; 0 without one) and the two together,
    against the anchor's prediction on the same maps, measured in alternation so that the
    machine's drifts fall on both alike."""
    rows = []

    def call(i: int) -> None:
        maps = fresh_maps(i)
        t0 = time.perf_counter()
        vote = shipped.predict(maps, seed=i + 10).vote
        t1 = time.perf_counter()
        shipped.probability(vote, maps != -1)
        t2 = time.perf_counter()
        anchor.predict(maps, seed=i + 10)
        if i >= 0:
            rows.append((t1 - t0, t2 - t1, t2 - t0, time.perf_counter() - t2))

    # the budget counts a round of both models
    timed(call, plan)
    network, calibration, calibrated, anchored = (list(c) for c in zip(*rows, strict=True))
    return {
        "network": network,
        "calibration": calibration,
        "calibrated": calibrated,
        "anchor": anchored,
    }


def time_paper(timed_steps: int = 1) -> dict:
    """Paper preset: encoder seconds, seconds per guided step (each of ``timed_steps`` steps
    timed alone after one warm-up step, on fresh maps), and the 30-step total."""
    predictor = Predictor.from_config(preset("paper"), seed=0, device="cpu")
    config = predictor.config
    model, generator = predictor.model, torch.Generator().manual_seed(0)
    cloud = subsample_points(point_cloud(), config.encoder.num_points, np.random.default_rng(0))
    points = torch.from_numpy(cloud[None])
    with torch.inference_mode():
        tokens = model.encode(points).repeat(K, 1, 1)  # warm-up
        t0 = time.perf_counter()
        tokens = model.encode(points).repeat(K, 1, 1)
        encode_s = time.perf_counter() - t0

    def run(i: int) -> None:
        observed = torch.from_numpy(np.ascontiguousarray(to_model_layout(fresh_maps(i, 1))))
        sample_occupancy(
            model,
            observed.repeat(K, 1, 1, 1),
            sampler="ddpm",
            steps=1,
            generator=generator,
            tokens=tokens,
            guidance=config.guidance,
        )

    steps = timed(run, Plan(repeats=timed_steps, warm=1, least=1))
    step_s = float(np.median(steps))
    return {
        "paper_params": predictor.num_parameters,
        "paper_encoder_s": round(encode_s, 3),
        "paper_step_s": round(step_s, 3),
        "paper_steps": config.steps,
        "paper_k4_s": round(encode_s + config.steps * step_s, 2),
        "paper_step_spread_s": spread(steps),
    }


def path_predictors() -> dict[str, Predictor]:
    """The shipped model once per execution path of the comparison (ONNX Runtime only when
    the ``onnx`` extra is installed)."""
    paths = {
        "bfloat16 frozen graphs": Predictor.load(
            device="cpu", precision="bfloat16", execution="frozen"
        ),
        "bfloat16 eager": Predictor.load(device="cpu", precision="bfloat16", execution="eager"),
        "float32 eager (NHWC)": Predictor.load(
            device="cpu", precision="float32", execution="eager"
        ),
        "float32 frozen graphs": Predictor.load(
            device="cpu", precision="float32", execution="frozen"
        ),
    }
    try:
        from scenesense_explore.predictor.frozen import OnnxDenoiser

        onnx = Predictor.load(device="cpu", precision="float32", execution="eager")
        onnx._denoisers["float32"] = OnnxDenoiser(onnx.model, threads=torch.get_num_threads())
        paths["float32 ONNX Runtime"] = onnx
    except ImportError:  # the onnx extra is not installed
        pass
    return paths


def step_inputs(predictor: Predictor, i: int, nchw: bool = False) -> tuple:
    """Fresh inputs of one denoiser step at the in-loop batch (``WINDOWS`` x K), in the
    predictor's number format and (unless ``nchw``) the NHWC layout the sampler feeds."""
    config, dtype = predictor.config, torch.float32
    if predictor.precision == "bfloat16":
        dtype = torch.bfloat16
    layout = torch.contiguous_format if nchw else torch.channels_last
    batch = WINDOWS * config.samples
    gen = torch.Generator().manual_seed(i + 100)
    x = torch.randn(batch, GRID_SHAPE[2], *GRID_SHAPE[:2], generator=gen)
    t = torch.tensor(
        int(torch.randint(1, config.schedule.num_train_timesteps, (1,), generator=gen))
    )
    maps = None
    if config.map_input:
        observed = torch.from_numpy(np.ascontiguousarray(to_model_layout(fresh_maps(i))))
        maps = predictor.model.map_channels(observed.repeat_interleave(config.samples, dim=0))
        maps = maps.to(dtype, memory_format=layout)
    return x.to(dtype, memory_format=layout), t, maps


def compare_paths(plan: Plan) -> dict:
    """Seconds of one denoiser step at the in-loop batch and of one whole ``WINDOWS``-window
    call ([min, median, max]) through each execution path, timed in alternation on the same
    fresh inputs, with each path's agreement with torch float32 eager: the largest absolute
    difference of one step's output and the share of the call's votes that are the same."""
    paths = path_predictors()
    reference = paths["float32 eager (NHWC)"]
    nchw = Predictor.load(device="cpu", precision="float32", execution="eager")
    nchw.model.to(memory_format=torch.contiguous_format)

    def step(predictor: Predictor, i: int, contiguous: bool = False) -> torch.Tensor:
        x, t, maps = step_inputs(predictor, i, contiguous)
        with torch.inference_mode():
            return predictor.denoiser()(x, t, map_channels=maps).float()

    def call(predictor: Predictor, i: int) -> np.ndarray:
        return predictor.predict(fresh_maps(i), seed=i + 10).vote

    names = [*paths, "float32 eager (NCHW)"]
    steps: dict[str, list[float]] = {n: [] for n in names}
    calls: dict[str, list[float]] = {n: [] for n in paths}
    for i in range(-plan.warm, 0):  # builds the graphs and sessions of these shapes
        for p in paths.values():
            step(p, i)
            call(p, i)
        step(nchw, i, True)
    want_step, want_vote = step(reference, 0), call(reference, 0)
    agreement = {}
    for name, p in [*paths.items(), ("float32 eager (NCHW)", nchw)]:
        got = step(p, 0, p is nchw)
        vote = call(p, 0) if p is not nchw else want_vote
        agreement[name] = {
            "max_abs_diff": float((got - want_step).abs().max()),
            "votes_equal": round(float((vote == want_vote).mean()), 5),
        }
    started = time.perf_counter()
    for i in range(plan.repeats):
        for name in names:
            p = nchw if name == "float32 eager (NCHW)" else paths[name]
            t0 = time.perf_counter()
            step(p, i, p is nchw)
            steps[name].append(time.perf_counter() - t0)
            if p is not nchw:
                t0 = time.perf_counter()
                call(p, i)
                calls[name].append(time.perf_counter() - t0)
        elapsed = time.perf_counter() - started
        if plan.budget_s is not None and i + 1 >= plan.least and elapsed > plan.budget_s:
            break
    rows = {}
    for name in names:
        rows[name] = {
            "step_s": spread(steps[name]),
            "call_s": spread(calls[name]) if name in calls else None,
            **agreement[name],
        }
    return {"paths": rows, "cpu": cpu_facts().to_dict(), "repeats": len(steps[names[0]])}


def compare_paths_avx2(repeats: int, threads: int = 2, timeout_s: float = 1800) -> dict:
    """:func:`compare_paths` in a subprocess under the AVX2 restriction on ``threads``
    threads (the variables act only when a process starts)."""
    env = {**os.environ, **AVX2_ENV, "OMP_NUM_THREADS": str(threads)}
    command = [sys.executable, __file__, "--paths-only", "--repeats", str(repeats)]
    command += ["--threads", str(threads)]
    done = subprocess.run(
        command, env=env, capture_output=True, text=True, timeout=timeout_s, check=True
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def print_paths(label: str, table: dict) -> None:
    """The comparison as a few readable lines."""
    cpu = table["cpu"]
    restricted = ", ".join(f"{k}={v}" for k, v in cpu["restrictions"].items()) or "none"
    print(
        f"execution paths, {label}: {cpu['model']}, {cpu['torch_threads']} threads, torch "
        f"dispatch {cpu['torch_capability']}, restrictions: {restricted} "
        f"(seconds [min, median, max] over {table['repeats']}; step: batch {WINDOWS} x K)"
    )
    for name, row in table["paths"].items():
        call = "-" if row["call_s"] is None else row["call_s"]
        print(
            f"  {name:24s} step {row['step_s']}  call {call}  max |diff| "
            f"{row['max_abs_diff']:.2g}  votes equal {row['votes_equal']:.4f}"
        )


def main(full: bool = False, paths: bool = False) -> dict:
    started = time.perf_counter()
    fast = FULL_PLAN if full else DEFAULT_PLAN
    in_loop_plan = Plan(20, 2, 3, None) if full else Plan(7, 2, 3, 12.0)
    lean = Predictor.load(device="cpu")  # the shipped model, in the format this CPU suits
    facts = lean.hardware or cpu_facts()
    # emulated bfloat16 is several times slower than float32: only --full times it there
    time_bfloat16 = full or facts.bfloat16_native
    times: dict[str, list[float]] = {}
    times["default_s"] = time_predict(lean, fast)
    before = Predictor.from_config(preset("lean"), seed=0, device="cpu")
    in_loop = time_in_loop_call(lean, before, in_loop_plan)
    times["four_windows_s"] = in_loop["network"]
    times["four_windows_calibration_s"] = in_loop["calibration"]
    times["four_windows_calibrated_s"] = in_loop["calibrated"]
    times["lean_6_steps_four_windows_k4_s"] = in_loop["anchor"]
    # the same model in both number formats (the shipped config names one of them)
    times["four_windows_float32_s"] = time_predict(lean, fast, windows=WINDOWS, precision="float32")
    if time_bfloat16:
        times["four_windows_bfloat16_s"] = time_predict(
            lean, fast, windows=WINDOWS, precision="bfloat16"
        )
        frozen = lean.denoiser("bfloat16")
        times["four_windows_loop_bfloat16_frozen_s"] = time_denoiser(lean, frozen, "bfloat16", fast)
        times["four_windows_loop_bfloat16_cast_s"] = time_denoiser(
            lean, frozen.denoiser, "bfloat16", fast
        )
        times["four_windows_loop_bfloat16_autocast_s"] = time_denoiser(
            lean, lean.model, "bfloat16", fast
        )
    # Also on one thread: when other processes share the two cores, torch's spinning worker
    # threads can slow small ops down by 10x or more, and one thread is then the robust choice.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    times["default_1thread_s"] = time_predict(lean, fast)
    torch.set_num_threads(threads)
    lean_cond = Predictor.from_config(preset("lean", conditioning=True), seed=0, device="cpu")
    times["lean_conditional_k4_s"] = time_predict(lean_cond, fast.scaled(1 / 3), rgbd=point_cloud())
    paper = time_paper(3 if full else 1)
    med = {k: float(np.median(v)) for k, v in times.items()}

    def ratio(a: str, b: str) -> float | None:
        return round(med[a] / med[b], 2) if a in med and b in med else None

    def fig(key: str) -> float | None:
        return round(med[key], 3) if key in med else None

    default_s, windows_s = med["default_s"], med["four_windows_s"]
    before_windows_s = med["lean_6_steps_four_windows_k4_s"]
    result = {
        "benchmark": "predictor",
        "default_s": round(default_s, 3),
        "paper_k4_s": paper["paper_k4_s"],
        "speedup": round(paper["paper_k4_s"] / default_s, 1),
        "four_windows_s": round(windows_s, 3),
        "lean_6_steps_four_windows_k4_s": round(before_windows_s, 3),
        "four_windows_ratio_to_lean_6_steps": ratio(
            "four_windows_s", "lean_6_steps_four_windows_k4_s"
        ),
        "four_windows_float32_s": fig("four_windows_float32_s"),
        "four_windows_bfloat16_s": fig("four_windows_bfloat16_s"),
        "bfloat16_speedup": ratio("four_windows_float32_s", "four_windows_bfloat16_s"),
        "four_windows_loop_bfloat16_frozen_s": fig("four_windows_loop_bfloat16_frozen_s"),
        "frozen_speedup": ratio(
            "four_windows_loop_bfloat16_cast_s", "four_windows_loop_bfloat16_frozen_s"
        ),
        "four_windows_loop_bfloat16_cast_s": fig("four_windows_loop_bfloat16_cast_s"),
        "four_windows_loop_bfloat16_autocast_s": fig("four_windows_loop_bfloat16_autocast_s"),
        "cast_speedup_over_autocast": ratio(
            "four_windows_loop_bfloat16_autocast_s", "four_windows_loop_bfloat16_cast_s"
        ),
        "four_windows_calibration_s": fig("four_windows_calibration_s"),
        "calibration": type(lean.calibration).__name__ if lean.calibration else None,
        "four_windows_calibrated_s": fig("four_windows_calibrated_s"),
        "four_windows_calibrated_ratio_to_lean_6_steps": ratio(
            "four_windows_calibrated_s", "lean_6_steps_four_windows_k4_s"
        ),
        "default_precision": lean.config.precision,
        "precision": lean.precision,
        "execution": lean.execution,
        "budget_s": BUDGET_S,
        "within_budget": windows_s <= BUDGET_S,
        "default_preset": lean.config.name,
        "default_sampler": lean.config.sampler,
        "default_steps": lean.config.steps,
        "default_samples": lean.config.samples,
        "default_params": lean.num_parameters,
        "default_step_ms": round(1000 * default_s / lean.config.steps, 1),
        "default_1thread_s": fig("default_1thread_s"),
        "lean_conditional_k4_s": fig("lean_conditional_k4_s"),
        **{k: v for k, v in paper.items() if k not in ("paper_k4_s", "paper_step_spread_s")},
        "torch_threads": torch.get_num_threads(),
        "mode": "full" if full else "default",
        "repeats": {k: len(v) for k, v in times.items()},
        "spread": {
            **{k: spread(v) for k, v in times.items()},
            "paper_step_s": paper["paper_step_spread_s"],
        },
        "cpu": facts.to_dict(),
    }
    print(f"execution: {lean.execution} on {facts.model} ({facts.logical_cores} logical cores)")
    print(
        f"shipped {lean.config.name} ({lean.config.sampler}, {lean.config.steps} steps, "
        f"{lean.num_parameters / 1e6:.2f} M params): {default_s:.3f} s for K = "
        f"{lean.config.samples}, {med['default_1thread_s']:.3f} s on one thread; {WINDOWS} "
        f"windows x K = {lean.config.samples}: {windows_s:.3f} s "
        f"{result['spread']['four_windows_s']} "
        f"(budget {BUDGET_S} s; lean at 6 steps, K = {K}: {before_windows_s:.3f} s); its "
        f"calibration ({result['calibration']}) adds {med['four_windows_calibration_s']:.3f} s: "
        f"{result['four_windows_calibrated_ratio_to_lean_6_steps']}x the anchor"
    )
    if time_bfloat16:
        print(
            f"sampling loop, {WINDOWS} windows: bfloat16 weights through frozen graphs "
            f"{med['four_windows_loop_bfloat16_frozen_s']:.3f} s, the same copy eagerly "
            f"{med['four_windows_loop_bfloat16_cast_s']:.3f} s ({result['frozen_speedup']}x), "
            f"autocast over float32 {med['four_windows_loop_bfloat16_autocast_s']:.3f} s"
        )
    else:
        print("bfloat16 is emulated on this CPU: its figures need --full")
    print(
        f"lean + RGB-D conditioning (guidance {lean_cond.config.guidance}): "
        f"{med['lean_conditional_k4_s']:.3f} s"
    )
    print(
        f"paper preset ({paper['paper_params'] / 1e6:.1f} M params): "
        f"{paper['paper_step_s']:.2f} s per guided step x {paper['paper_steps']} "
        f"+ {paper['paper_encoder_s']:.2f} s encoder = {paper['paper_k4_s']:.1f} s; "
        f"lean default is {result['speedup']}x faster"
    )
    if paths or full:
        plan = Plan(10 if full else 5, 1, 3, None if full else 30.0)
        native = compare_paths(plan)
        print_paths("native", native)
        avx2 = compare_paths_avx2(plan.repeats)
        print_paths("AVX2-restricted (ONNX Runtime ignores the restriction)", avx2)
        result["paths"] = {"native": native["paths"], "avx2": avx2["paths"]}
        result["paths_repeats"] = {"native": native["repeats"], "avx2": avx2["repeats"]}
        result["paths_avx2_cpu"] = avx2["cpu"]
    result["wall_s"] = round(time.perf_counter() - started, 1)
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="the long run, paths included")
    parser.add_argument(
        "--compare-paths", action="store_true", help="time each execution path side by side"
    )
    parser.add_argument("--paths-only", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--repeats", type=int, default=5, help=argparse.SUPPRESS)
    parser.add_argument("--threads", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.paths_only:  # the AVX2 subprocess of --compare-paths
        print(json.dumps(compare_paths(Plan(args.repeats, 1, 3, None))))
    else:
        main(full=args.full, paths=args.compare_paths)
