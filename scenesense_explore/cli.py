"""The ``scenesense-explore`` command: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, get_args

# ---------------------------------------------------------------------- argument types
# argparse ``type=`` functions: a bad value exits with code 2 and one line that names the
# option, what it allows and what it got, before anything is loaded or run.


def _number(
    parse: Callable[[str], Any], text: str, allowed: str, ok: Callable[[Any], bool] | None = None
) -> Any:
    """``text`` parsed as an int or a finite float that ``ok`` accepts, or an argparse error
    that says what is ``allowed``."""
    try:
        value = parse(text)
    except ValueError:
        value = None
    if value is None or not math.isfinite(value) or (ok is not None and not ok(value)):
        raise argparse.ArgumentTypeError(f"must be {allowed}, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """Any finite number (coordinates, angles)."""
    return _number(float, text, "a finite number")


def positive_float(text: str) -> float:
    """A finite number > 0 (durations, periods, scales, sizes, learning rates)."""
    return _number(float, text, "a finite number > 0", lambda v: v > 0)


def non_negative_float(text: str) -> float:
    """A finite number >= 0 (latencies, margins, weights)."""
    return _number(float, text, "a finite number >= 0", lambda v: v >= 0)


def unit_interval(text: str) -> float:
    """A number in [0, 1] (vote thresholds, weights that are shares)."""
    return _number(float, text, "a number in [0, 1]", lambda v: 0 <= v <= 1)


def fraction(text: str) -> float:
    """A number in (0, 1] (coverage targets)."""
    return _number(float, text, "a number in (0, 1]", lambda v: 0 < v <= 1)


def positive_int(text: str) -> int:
    """An integer >= 1 (counts, workers, steps, iterations, samples, pixels)."""
    return _number(int, text, "an integer >= 1", lambda v: v >= 1)


def non_negative_int(text: str) -> int:
    """An integer >= 0 (seeds, warm-up steps)."""
    return _number(int, text, "an integer >= 0", lambda v: v >= 0)


def setting(text: str) -> tuple[str, int | float | str]:
    """``FIELD=VALUE`` (a number where it reads as one): a custom robot or sensor value."""
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected FIELD=VALUE, got {text!r}")
    for parse in (int, float):
        try:
            return name, parse(value)
        except ValueError:
            pass
    return name, value


def _add_regime_options(p: argparse.ArgumentParser) -> None:
    """The robot platform and the camera, as presets with custom values."""
    from scenesense_explore.robots import ROBOT_FIELDS, ROBOT_PRESETS
    from scenesense_explore.sensors import CAMERA_PRESETS

    p.add_argument("--robot", choices=sorted(ROBOT_PRESETS), default="default", help="platform")
    p.add_argument(
        "--robot-set",
        type=setting,
        nargs="+",
        default=(),
        metavar="FIELD=VALUE",
        help=f"custom robot values ({', '.join(ROBOT_FIELDS)})",
    )
    p.add_argument(
        "--sensor",
        choices=list(CAMERA_PRESETS),
        default=None,
        help="camera preset (default: the ideal camera at --resolution pixels a side)",
    )
    p.add_argument(
        "--sensor-set",
        type=setting,
        nargs="+",
        default=(),
        metavar="FIELD=VALUE",
        help="custom camera values (CameraConfig fields, e.g. max_range=3.5)",
    )
    p.add_argument(
        "--resolution",
        type=positive_int,
        default=None,
        help="camera pixels per side (default 128; with --sensor, its width)",
    )


def _regime(args: argparse.Namespace):
    """(robot spec, camera config) from the regime options."""
    from scenesense_explore.robots import robot_preset
    from scenesense_explore.sensors import camera_preset

    robot = robot_preset(args.robot, **dict(args.robot_set))
    values = dict(args.sensor_set)
    if args.sensor is None:
        side = args.resolution or 128
        camera = camera_preset("ideal", **{"width": side, "height": side, **values})
    else:
        if args.resolution is not None:
            values.setdefault("width", args.resolution)
        camera = camera_preset(args.sensor, **values)
    return robot, camera


def _house_formats() -> str:
    from scenesense_explore.houses import MESH_FORMATS, PLAN_FORMATS

    return "/".join(MESH_FORMATS + PLAN_FORMATS)


def house_file(text: str) -> str:
    """A path to a house mesh or floor plan, known by its suffix (whether the file exists
    is checked when it is loaded, with the loader's own message)."""
    from scenesense_explore.houses import MESH_FORMATS, PLAN_FORMATS

    if Path(text).suffix.lower() not in MESH_FORMATS + PLAN_FORMATS:
        raise argparse.ArgumentTypeError(
            f"must be a path to a {_house_formats()} file, got {text!r}"
        )
    return text


def house_spec(text: str) -> int | str:
    """A procedural house seed (an integer >= 0), a generator and seed (``office:7``) or a
    path to a mesh or floor plan."""
    from scenesense_explore.houses import is_generator_spec, parse_generator_spec

    if is_generator_spec(text):
        try:
            parse_generator_spec(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return text
    try:
        seed = int(text)
    except ValueError:
        seed = None
    if seed is not None:
        if seed < 0:
            raise argparse.ArgumentTypeError(
                f"house seed must be >= 0, got {text} (a house is a seed >= 0 or a path to a "
                f"{_house_formats()} file)"
            )
        return seed
    try:
        return house_file(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"must be a house seed >= 0, GENERATOR:SEED (e.g. office:7) or a path to a "
            f"{_house_formats()} file, got {text!r}"
        ) from None


def _floor_plan_value(name: str, parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """An argparse type for the ``FloorPlanConfig`` field ``name``, checked by the config
    itself so that its ranges live in one place."""
    from scenesense_explore.houses import FloorPlanConfig

    def check(text: str) -> Any:
        value = _number(parse, text, "an integer" if parse is int else "a finite number")
        try:
            FloorPlanConfig(**{name: value})
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return value

    return check


def _add_house_options(p: argparse.ArgumentParser) -> None:
    """The options for house files, the same on every command that takes one."""
    from scenesense_explore.houses import FloorPlanConfig
    from scenesense_explore.houses.loading import UpAxis

    plan = FloorPlanConfig()
    g = p.add_argument_group("house files: meshes (.glb/.gltf/.obj/.ply) and floor plans")
    g.add_argument(
        "--up-axis",
        choices=get_args(UpAxis),
        default="auto",
        help="up axis of a mesh (auto: y for glTF, z otherwise)",
    )
    g.add_argument("--unit-scale", type=positive_float, default=1.0, help="mesh units to metres")
    g.add_argument(
        "--allow-non-manifold",
        action="store_true",
        help="accept non-manifold meshes (most real scans: adjacent boxes share edges)",
    )
    g.add_argument(
        "--pixel-size",
        type=_floor_plan_value("pixel_size_m", float),
        default=plan.pixel_size_m,
        help="floor plan: m per pixel",
    )
    g.add_argument(
        "--wall-height",
        type=_floor_plan_value("wall_height_m", float),
        default=plan.wall_height_m,
        help="floor plan: metres",
    )
    g.add_argument(
        "--occupied-below",
        type=_floor_plan_value("occupied_below", int),
        default=plan.occupied_below,
        help="floor plan: grey levels below this are walls",
    )
    g.add_argument("--no-ceiling", action="store_true", help="floor plan: leave the top open")


def _house_options(args: argparse.Namespace) -> dict:
    return {
        "up_axis": args.up_axis,
        "unit_scale": args.unit_scale,
        "allow_non_manifold": args.allow_non_manifold,
        "pixel_size_m": args.pixel_size,
        "wall_height_m": args.wall_height,
        "occupied_below": args.occupied_below,
        "ceiling": not args.no_ceiling,
    }


def _house_from_args(args: argparse.Namespace):
    from scenesense_explore.houses import make_house

    spec = args.mesh or args.floorplan
    generator = {} if spec else {"generator": args.generator}
    return make_house(spec or args.seed, **_house_options(args), **generator)


def cmd_house(args: argparse.Namespace) -> int:
    """Write a house's mesh, ground truth and top-down picture."""
    from scenesense_explore.houses import export_mesh, split_of
    from scenesense_explore.houses.floorplan import write_floorplan
    from scenesense_explore.houses.render import save_house_picture

    t0 = time.perf_counter()
    house = _house_from_args(args)
    build_s = time.perf_counter() - t0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mesh_path = export_mesh(house.mesh, out / f"house.{args.format}")
    gt_path = out / "ground_truth.npz"
    house.ground_truth.save(gt_path)
    picture = save_house_picture(house, out / "house.png")
    files = {"mesh": str(mesh_path), "ground_truth": str(gt_path), "picture": str(picture)}
    if args.write_plan:
        files["floorplan"] = str(write_floorplan(house, out / "floorplan.png", args.pixel_size))
    gt = house.ground_truth
    summary = {
        "name": house.name,
        "seed": house.seed,
        "split": split_of(house.seed) if house.seed is not None else None,
        "floor_area_m2": round(house.floor_area, 2),
        "rooms": [{"name": r.name, "kind": r.kind, "rect": r.rect} for r in house.rooms],
        "start_pose": [float(v) for v in house.start_pose],
        "grid_shape": list(gt.shape),
        "grid_origin_m": [float(v) for v in gt.origin],
        "voxel_size_m": gt.voxel_size,
        "occupied_voxels": int(gt.occupancy.sum()),
        "build_seconds": round(build_s, 3),
        "files": files,
    }
    (out / "house.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    return 0


def _planner_overrides(args: argparse.Namespace) -> dict:
    """The frontier explorer settings given on the command line (unset flags leave the
    method's own)."""
    given = (("planner", args.ompl_planner), ("iterations", args.iterations))
    ompl = {k: v for k, v in given if v is not None}
    settings: dict = {"ompl": ompl} if ompl else {}
    if args.goal_rule is not None:
        settings["goal_rule"] = args.goal_rule
    if args.soft_weight is not None:
        settings["soft_weight"] = args.soft_weight
    return settings


def _episode_config(args: argparse.Namespace):
    from scenesense_explore.runners import EpisodeConfig, LatencyModel, LoopConfig

    robot, camera = _regime(args)
    loop = LoopConfig(kind=args.loop)
    if args.replan_period is not None:
        loop = dataclasses.replace(loop, replan_period_s=args.replan_period)
    if args.switch_margin is not None:
        loop = dataclasses.replace(loop, switch_margin=args.switch_margin)
    return EpisodeConfig(
        seed=args.seed,
        method=args.method,
        planner=args.planner,
        planner_settings=_planner_overrides(args),
        loop=loop,
        latency=LatencyModel(args.latency, args.latency_s),
        camera=camera,
        robot=robot,
        time_limit_s=args.time_limit,
        coverage_target=args.coverage_target,
        start_pose=None if args.start is None else tuple(args.start),
        no_return_as_free=args.no_return_as_free,
        stop_trust=args.stop_trust,
        stop_free_below=args.stop_free_below,
    )


def cmd_explore(args: argparse.Namespace) -> int:
    """Run one exploration episode and write its metrics, trajectory and pictures."""
    from scenesense_explore.houses import make_house
    from scenesense_explore.runners import run_episode
    from scenesense_explore.runners.report import write_episode
    from scenesense_explore.runners.video import EpisodeVideo, VideoConfig

    config = _episode_config(args)
    video = None
    if args.video:
        frames = VideoConfig(frame_period_s=args.video_period)
        video = EpisodeVideo(Path(args.out) / "video.mp4", config.time_limit_s, frames)
    house = make_house(args.house, **_house_options(args))  # house_spec
    result = run_episode(house, config, progress=not args.quiet, on_step=video)
    paths = write_episode(result, Path(args.out))
    if video is not None:
        paths.append(video.close())
    m = result.metrics
    print(
        f"{m['house']} {m['method']} ({m['loop']}): coverage {m['coverage_final']:.1%} "
        f"(floor area {m['area_coverage_final']:.1%} of {m['reachable_floor_m2']:.0f} m²) in "
        f"{m['sim_time_s']:.0f} s ({m['end_detail']}), time to 90 %: {m['time_to_90_s']}, "
        f"stops {m['stops']} ({m['stop_time_s']:.1f} s), pauses {m['pauses']} "
        f"({m['pause_time_s']:.1f} s), collisions {m['collisions']}, "
        f"min clearance {m['min_clearance_m']:.3f} m"
    )
    print(f"wrote {', '.join(str(p) for p in paths)}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """Two runs of one house side by side: their figures, their pictures and their videos."""
    from scenesense_explore.runners.report import side_by_side
    from scenesense_explore.runners.video import find_video, side_by_side_video

    runs = [Path(args.run_a), Path(args.run_b)]
    metrics = []
    for run in runs:
        if not (run / "metrics.json").exists():
            raise ValueError(f"{run} is not a run folder (no metrics.json): use explore --out")
        metrics.append(json.loads((run / "metrics.json").read_text()))
    if metrics[0]["house"] != metrics[1]["house"]:
        raise ValueError(
            f"the runs explore different houses ({metrics[0]['house']}, {metrics[1]['house']})"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    titles = [
        f"{m['method']} ({m['loop']}): {run.name}" for m, run in zip(metrics, runs, strict=True)
    ]
    paths = [side_by_side([r / "run.png" for r in runs], titles, out / "compare.png")]
    if args.video:
        paths.append(side_by_side_video([find_video(r) for r in runs], titles, out / "compare"))
    print(_table(metrics))
    print(f"wrote {', '.join(str(p) for p in paths)}")
    return 0


DEMO_METHODS = ("conservative", "optimistic", "scenesense-vote")
# one planner for all, replanning while moving (where prediction changes the most:
# experiments/results/headline_rh/)
DEMO_ARGS = ("--ompl-planner", "BITstar", "--iterations", "1000", "--loop", "receding_horizon")
# the prediction methods' soft weight chosen for predictor v2 on validation houses
# (experiments/results/vote_tuning/), as the headline runs them
DEMO_SOFT_WEIGHT = 0.0


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job: explore the default test house with both baselines and with SceneSense
    predictions (the same OMPL planner and loop for all), print a table and draw the house explored
    without and with prediction side by side."""
    from scenesense_explore.houses import seeds_for
    from scenesense_explore.houses.render import save_house_picture
    from scenesense_explore.planners import METHODS
    from scenesense_explore.runners import run_episode
    from scenesense_explore.runners.report import side_by_side, write_episode

    house = seeds_for("test", 1)[0]
    out = Path(args.out)
    rows = []
    for method in DEMO_METHODS:
        predicts = METHODS[method].prediction is not None
        soft = ["--soft-weight", str(DEMO_SOFT_WEIGHT)] if predicts else []
        ns = build_parser().parse_args(
            ["explore", "--house", str(house), "--method", method, "--out", str(out / method)]
            + [*DEMO_ARGS, *soft]
        )
        result = run_episode(house, _episode_config(ns), progress=True)
        write_episode(result, out / method)
        rows.append(result.metrics)
        if method == DEMO_METHODS[0]:
            save_house_picture(result.env.house, out / "house.png")
    print(_table(rows))
    print(_prediction_path())
    baselines = [r for r in rows if r["prediction"] is None]
    best = min(baselines, key=lambda r: r["time_to_90_s"] or float("inf"))["method"]
    picture = side_by_side(
        [out / best / "run.png", out / DEMO_METHODS[-1] / "run.png"],
        [f"without prediction ({best})", f"with prediction ({DEMO_METHODS[-1]})"],
        out / "with_without.png",
    )
    print(f"results in {out}/ (the two runs side by side: {picture})")
    return 0


def _prediction_path() -> str:
    """Which number format and execution path the shipped predictor ran, on which CPU: the
    prediction time depends on both (10-20x between hosts)."""
    from scenesense_explore.predictor.hardware import cpu_facts
    from scenesense_explore.runners.prediction import shared_predictor

    facts = cpu_facts()
    return (
        f"prediction: {shared_predictor(None).execution} on {facts.model} "
        f"({facts.logical_cores} cores, torch {facts.torch_threads} threads)"
    )


def _table(rows: list[dict]) -> str:
    cols = [
        ("method", "{}"),
        ("coverage_final", "{:.1%}"),
        ("time_to_90_s", "{:.1f}"),
        ("stops", "{}"),
        ("stop_time_s", "{:.1f}"),
        ("pauses", "{}"),
        ("pause_time_s", "{:.1f}"),
        ("collisions", "{}"),
        ("min_clearance_m", "{:.3f}"),
        ("path_length_m", "{:.1f}"),
        ("planning_ms_median", "{:.1f}"),
        ("prediction_ms_median", "{:.0f}"),
    ]
    head = " | ".join(c for c, _ in cols)
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(" | ".join("-" if r.get(c) is None else f.format(r[c]) for c, f in cols))
    return "\n".join(lines)


def cmd_datagen(args: argparse.Namespace) -> int:
    """Record predictor training data by exploring the houses of a split."""
    from scenesense_explore.runners.datagen import DatagenConfig, generate

    robot, camera = _regime(args)
    cfg = DatagenConfig(
        split=args.split,
        houses=args.houses,
        first_seed=args.first_seed,
        policies=tuple(args.policies),
        episode_time_s=args.episode_time,
        record_every_s=args.record_every,
        seed=args.seed,
        generator=args.generator,
        points=0 if args.no_points else DatagenConfig.points,
        house_files=tuple(args.house or ()),
        house_options=_house_options(args),
        robot=robot,
        camera=camera,
    )
    paths = generate(cfg, Path(args.out))
    print(f"{len(paths)} shards in {args.out}")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Fit a checkpoint's vote -> probability calibration on a validation split and store it."""
    from scenesense_explore.predictor import calibrate_checkpoint
    from scenesense_explore.predictor.scores import distance_spans, span_label

    kind = "distance" if args.by_distance else args.kind
    fitted = calibrate_checkpoint(args.checkpoint, args.data, k=args.k, steps=args.steps, kind=kind)
    if kind == "context":
        hidden = [w.shape[0] for w in fitted.weights[:-1]]
        print(f"context MLP on {len(fitted.features)} features, hidden layers {hidden}")
        print(f"stored in {args.checkpoint / 'config.json'}")
        return 0
    if kind == "distance":
        named = [
            (f"{span_label(lo, hi)} m", table)
            for (lo, hi), table in zip(distance_spans(fitted.edges_m), fitted.tables, strict=True)
        ]
    else:
        named = [("", fitted)]
    for name, table in named:
        if name:
            print(f"distance to the nearest observed voxel {name}:")
        for vote, prob, n in zip(table.votes, table.probability, table.voxels, strict=True):
            print(f"  vote {vote:.2f}: occupied {prob:.3f} ({n:,} band voxels)")
    print(f"stored in {args.checkpoint / 'config.json'}")
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    """Train the occupancy diffusion model on datagen shards."""
    import shlex

    from scenesense_explore.predictor.training import train

    result = train(
        args.data,
        args.preset,
        args.out,
        steps=args.steps,
        batch_size=args.batch_size,
        lr=args.lr,
        warmup=args.warmup,
        seed=args.seed,
        device=args.device,
        resume=not args.no_resume,
        checkpoint_every=args.checkpoint_every,
        conditioning=args.conditioning,
        known_weight=args.known_weight,
        band_weight=args.band_weight,
        metadata={"command": "scenesense-explore " + shlex.join(sys.argv[1:])},
        precision=args.precision,
        init_from=args.init_from,
    )
    print(result)
    return 0


def cmd_predict_eval(args: argparse.Namespace) -> int:
    """Compare the predictor with the running map on recorded test-house trajectories."""
    from scenesense_explore.predictor import Predictor
    from scenesense_explore.predictor.evaluation import evaluate_predictor
    from scenesense_explore.predictor.report import save_eval_plot

    predictor = Predictor.load(args.checkpoint)
    data = args.data or Path("runs/data") / args.split
    result = evaluate_predictor(
        predictor,
        data,
        k=args.k,
        steps=args.steps,
        seed=args.seed,
        max_samples=args.max_samples,
        threshold=args.threshold,
        calibrated=args.calibrated,
    )
    result["split"] = args.split
    result["data"] = str(data)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "eval.json").write_text(json.dumps(result, indent=2))
    save_eval_plot(result, out / "eval.png")
    from scenesense_explore.predictor.scores import best_trivial, score_at

    best = best_trivial(result["trivial"])
    blocks = {"model": result["model"], "running map": result["running_map"]}
    blocks[f"best trivial: {best}"] = result["trivial"][best]
    rows = ["f1", "iou", "precision", "recall", "f1_unobserved", "iou_unobserved"]
    rows += ["band.false_free", "band.false_occupied", "columns.false_free"]
    rows += ["columns.false_occupied"]
    print(f"{'score':24s}" + "".join(f"{name:>30s}" for name in blocks))
    for key in rows:
        values = [score_at(b, key) for b in blocks.values()]
        print(f"{key:24s}" + "".join(f"{'-' if v is None else f'{v:.4f}':>30s}" for v in values))
    shares = [f"{c['vote']:.2f}: {c['occupied_share']}" for c in result["calibration"]]
    print("band calibration (vote: share occupied): " + ", ".join(shares))
    print(f"FID/KID: {result['fid_kid']}")
    print(f"wrote {out / 'eval.json'} and {out / 'eval.png'}")
    return 0


def cmd_predict_ablation(args: argparse.Namespace) -> int:
    """The paper's ablations on one test house: steps, guidance, conditioning/inpainting."""
    from scenesense_explore.predictor import Predictor
    from scenesense_explore.predictor.report import run_ablation

    predictor = Predictor.load(args.checkpoint)
    unconditional = None
    if predictor.conditional:  # the conditioning "off" row: an inpainting-only model
        unconditional = Predictor.load(args.unconditional)
        if unconditional.conditional:
            raise ValueError(f"--unconditional {args.unconditional} is a conditional model")
    data = args.data or Path("runs/data") / "test"
    table = run_ablation(
        predictor,
        data,
        Path(args.out),
        house=args.house,
        max_samples=args.max_samples,
        seed=args.seed,
        unconditional=unconditional,
    )
    print(table)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run every episode of a sweep config not yet in its output folder, then report."""
    from scenesense_explore.runners.sweep import SweepConfig, run_sweep
    from scenesense_explore.runners.sweep_report import write_report

    config = SweepConfig.from_toml(args.config)
    out = args.out or Path("runs/sweeps") / args.config.stem
    try:
        outcome = run_sweep(
            config,
            out,
            backend=args.backend,
            workers=args.workers,
            address=args.address,
            force=args.force,
            retry_failed=args.retry_failed,
            measured_workers=args.measured_workers,
        )
    except KeyboardInterrupt as exc:  # SweepInterrupted (SIGINT, SIGTERM) or a bare Ctrl-C
        _print_resume(args, config, out, exc)
        return getattr(exc, "exit_code", 130)
    print(
        f"{len(outcome.rows)} episodes in {out} ({outcome.ran} run now, {outcome.skipped} "
        f"already done, {outcome.failed} failed)"
    )
    if not args.no_report:
        paths = write_report(out)
        print(f"report: {paths[0]}")
    return 0


def _print_resume(args: argparse.Namespace, config, out: Path, exc: KeyboardInterrupt) -> None:
    """Tell an interrupted sweep's user what is kept and the command that resumes it."""
    import shlex

    from scenesense_explore.runners.sweep import RESULTS_FILE, job_key, read_rows

    kept = {job_key(r["job"]) for r in read_rows(out / RESULTS_FILE)}
    jobs = config.jobs()
    done = sum(job_key(j) in kept for j in jobs)
    what = f" by {exc}" if str(exc) else ""
    command = "scenesense-explore " + shlex.join(getattr(args, "argv", sys.argv[1:]))
    print(
        f"\ninterrupted{what}: {done} of {len(jobs)} episodes are done and kept in {out}; "
        f"rerun the same command to resume:\n  {command}",
        file=sys.stderr,
    )


def cmd_report(args: argparse.Namespace) -> int:
    """Write a sweep folder's report, summaries and plots."""
    from scenesense_explore.runners.sweep_report import write_report

    paths = write_report(args.results, args.out)
    print(f"wrote {', '.join(str(p) for p in paths)}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Rerun the published sweeps and benchmarks into a fresh folder and check them against
    the committed results; 1 when anything disagrees."""
    import time

    from scenesense_explore.runners.reproduce import (
        format_checks,
        load_manifest,
        publish,
        reproduce,
    )

    if args.publish and args.quick:
        raise ValueError("--publish copies whole reruns: drop --quick")
    manifest = load_manifest(args.manifest)
    t0 = time.perf_counter()
    try:
        checks = reproduce(
            manifest,
            args.out,
            quick=args.quick,
            only=args.only,
            workers=args.workers,
            benchmarks=not args.no_benchmarks,
        )
    except KeyboardInterrupt as exc:
        command = "scenesense-explore " + " ".join(args.argv)
        print(f"\ninterrupted: finished episodes are kept; rerun to resume:\n  {command}")
        return getattr(exc, "exit_code", 130)
    print(format_checks(checks))
    print(
        f"{len(checks)} claims checked in {time.perf_counter() - t0:.0f} s; {args.out}/check.json"
    )
    if args.publish:
        written = publish(manifest, args.out, args.only)
        print("published: " + ", ".join(str(p) for p in written))
    return 0 if all(c.passed for c in checks) else 1


CLI_PRESETS = ("lean", "lean-map", "paper")
CLI_PRECISIONS = ("float32", "bfloat16")  # the predictor's PRECISIONS (a test checks)
CLI_CALIBRATIONS = ("levels", "distance", "context")  # the predictor's CALIBRATIONS (ditto)

# ---------------------------------------------------------------------- the parser
# One function per subcommand: each adds its parser to ``sub`` and sets ``func``.


def _add_house_parser(sub: argparse._SubParsersAction) -> None:
    from scenesense_explore.houses import GENERATORS, MESH_FORMATS, PLAN_FORMATS

    p = sub.add_parser("house", help="generate (or load) a house; write mesh, ground truth, PNG")
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--seed", type=non_negative_int, default=0, help="procedural house seed (default 0)"
    )
    src.add_argument("--mesh", type=Path, help="a .glb/.gltf/.obj/.ply house mesh instead")
    src.add_argument(
        "--floorplan",
        type=Path,
        help=f"a 2-D floor plan ({', '.join(PLAN_FORMATS)}; HouseExpo JSON) to extrude",
    )
    p.add_argument(
        "--generator",
        choices=tuple(GENERATORS),
        default="default",
        help="procedural generator setting for --seed (apartment, office: the large worlds)",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument(
        "--format",
        choices=[f.lstrip(".") for f in MESH_FORMATS],
        default="ply",
        help="mesh format",
    )
    p.add_argument(
        "--write-plan",
        action="store_true",
        help="also write floorplan.png, a floor plan at --pixel-size that --floorplan reloads",
    )
    _add_house_options(p)
    p.set_defaults(func=cmd_house)


def _add_explore_parser(sub: argparse._SubParsersAction) -> None:
    from scenesense_explore.planners import (
        GOAL_RULES,
        PLANNERS,
        TRUSTS,
        method_names,
        planner_names,
    )
    from scenesense_explore.runners import LATENCY_KINDS, LOOPS

    p = sub.add_parser("explore", help="run one exploration episode and write its metrics")
    p.add_argument(
        "--house",
        type=house_spec,
        default="9",
        help="procedural seed, GENERATOR:SEED (e.g. office:7, apartment:9) or a mesh or "
        "floor-plan path (default 9, a test house)",
    )
    p.add_argument(
        "--start",
        type=finite_float,
        nargs=3,
        metavar=("X", "Y", "YAW"),
        default=None,
        help="start pose (m, m, rad); default: the house's (for files, the most open spot "
        "of the largest area the robot can reach)",
    )
    p.add_argument(
        "--method",
        choices=method_names(),
        default="conservative",
        help="a named preset: a planner plugin plus its settings",
    )
    p.add_argument(
        "--planner",
        choices=planner_names(),
        default=None,
        help="the planner plugin (default: the method's)",
    )
    p.add_argument("--seed", type=non_negative_int, default=0, help="episode seed")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--goal-rule", choices=GOAL_RULES, default=None, help="frontier goal rule")
    p.add_argument(
        "--ompl-planner", choices=sorted(PLANNERS), default=None, help="the OMPL algorithm"
    )
    p.add_argument("--iterations", type=positive_int, default=None, help="OMPL iteration budget")
    p.add_argument(
        "--soft-weight",
        type=non_negative_float,
        default=None,
        help="prediction methods: extra metres per metre through predicted occupancy (0: none)",
    )
    p.add_argument("--loop", choices=LOOPS, default=LOOPS[0], help="the exploration loop")
    p.add_argument(
        "--replan-period",
        type=positive_float,
        default=None,
        help="receding horizon: s between cycles",
    )
    p.add_argument(
        "--switch-margin",
        type=non_negative_float,
        default=None,
        help="receding horizon: how much better a new goal must be to switch",
    )
    p.add_argument(
        "--latency",
        choices=LATENCY_KINDS,
        default="measured",
        help="how planning compute is charged to simulated time",
    )
    p.add_argument(
        "--latency-s", type=non_negative_float, default=0.1, help="seconds per plan for 'fixed'"
    )
    _add_regime_options(p)
    p.add_argument(
        "--stop-trust",
        choices=TRUSTS,
        default=None,
        help="what the robot trusts for stopping, capping its speed (default: the method's)",
    )
    p.add_argument(
        "--stop-free-below",
        type=fraction,
        default=0.5,
        help="'predicted' trust: unobserved columns predicted occupied below this are free",
    )
    p.add_argument("--time-limit", type=positive_float, default=600.0, help="simulated seconds")
    p.add_argument("--coverage-target", type=fraction, default=0.95)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--no-return-as-free",
        action="store_true",
        help="camera rays with no return mark free space up to the range (voxblox-style; "
        "default: they observe nothing, as in OctoMap)",
    )
    _add_house_options(p)
    p.add_argument(
        "--video", action="store_true", help="also write video.mp4 (a GIF without ffmpeg)"
    )
    p.add_argument("--video-period", type=positive_float, default=0.5, help="simulated s per frame")
    p.set_defaults(func=cmd_explore)


def _add_compare_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="two runs of one house side by side")
    p.add_argument("run_a", type=Path, help="a run folder (explore --out)")
    p.add_argument("run_b", type=Path)
    p.add_argument("--out", type=Path, default=Path("runs/compare"), help="output folder")
    p.add_argument("--video", action="store_true", help="also the two videos side by side")
    p.set_defaults(func=cmd_compare)


def _add_datagen_parser(sub: argparse._SubParsersAction) -> None:
    from scenesense_explore.houses import GENERATORS, SPLITS
    from scenesense_explore.runners.datagen import DATAGEN_POLICIES, DatagenConfig

    p = sub.add_parser("datagen", help="record predictor training data from explored houses")
    p.add_argument("--split", choices=SPLITS, default="train")
    p.add_argument("--houses", type=positive_int, default=24, help="number of houses of the split")
    p.add_argument(
        "--first-seed",
        type=non_negative_int,
        default=0,
        help="the split's houses from this seed on (runs over disjoint seeds may share --out)",
    )
    p.add_argument(
        "--policies",
        nargs="+",
        choices=tuple(DATAGEN_POLICIES),
        default=list(DatagenConfig.policies),
        help="planners and loops that drive the houses, taking turns",
    )
    p.add_argument(
        "--no-points",
        action="store_true",
        help="leave the RGB-D point clouds out (unconditional models need none)",
    )
    p.add_argument(
        "--generator",
        choices=tuple(GENERATORS),
        default="default",
        help="procedural generator setting (varied, varied-sparse: the predictor's training "
        "houses, the second with little or no furniture; wide-thin-bare: its generalisation "
        "set; apartment, office: the large worlds)",
    )
    p.add_argument(
        "--house",
        type=house_file,
        nargs="+",
        default=None,
        help="mesh or floor-plan files to explore instead of the split's houses",
    )
    _add_regime_options(p)
    _add_house_options(p)
    p.add_argument(
        "--episode-time", type=positive_float, default=150.0, help="simulated s per house"
    )
    p.add_argument(
        "--record-every", type=positive_float, default=1.0, help="simulated s per sample"
    )
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(func=cmd_datagen)


def _add_train_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the occupancy diffusion model")
    p.add_argument("--data", type=Path, required=True, help="folder of datagen shards")
    # the predictor's PRESETS, spelled out: importing the predictor loads torch (a test
    # checks that the two agree)
    p.add_argument("--preset", choices=CLI_PRESETS, default="lean")
    p.add_argument(
        "--conditioning",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="RGB-D conditioning (default: the preset's)",
    )
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--steps", type=positive_int, default=20_000)
    p.add_argument("--batch-size", type=positive_int, default=16)
    p.add_argument("--lr", type=positive_float, default=1e-4)
    p.add_argument("--warmup", type=non_negative_int, default=500)
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--device", default=None, help="cpu or cuda (default: cuda if available)")
    p.add_argument("--checkpoint-every", type=positive_int, default=500)
    p.add_argument(
        "--known-weight",
        type=unit_interval,
        default=1.0,
        help="loss weight of the voxels the recorded map observed (unknown ones weigh 1)",
    )
    p.add_argument(
        "--band-weight",
        type=positive_float,
        default=1.0,
        help="loss weight of the robot's height band (0.1-1.0 m) against the other layers",
    )
    p.add_argument(
        "--precision",
        choices=CLI_PRECISIONS,
        default="float32",
        help="number format of the forward pass (bfloat16: autocast, ~1.4x faster on AMX CPUs)",
    )
    p.add_argument(
        "--init-from",
        type=Path,
        default=None,
        help="checkpoint directory whose weights start the run (e.g. a longer schedule)",
    )
    p.add_argument("--no-resume", action="store_true", help="start over, deleting checkpoints")
    p.set_defaults(func=cmd_train)


def _add_sampling_options(p: argparse.ArgumentParser) -> None:
    """The votes and sampler steps of a prediction, the same on calibrate and predict-eval."""
    p.add_argument(
        "--k",
        type=positive_int,
        default=None,
        help="samples voted per prediction (default: checkpoint's)",
    )
    p.add_argument(
        "--steps", type=positive_int, default=None, help="sampler steps (default: preset's)"
    )


def _add_calibrate_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate", help="fit a checkpoint's vote -> probability table on validation data"
    )
    p.add_argument("--checkpoint", type=Path, required=True, help="checkpoint directory")
    p.add_argument("--data", type=Path, required=True, help="validation shards")
    _add_sampling_options(p)
    p.add_argument(
        "--kind",
        choices=CLI_CALIBRATIONS,
        default="levels",
        help="one vote table; one per bin of distance to the nearest observed voxel; or a "
        "small MLP on the vote's neighbourhood",
    )
    p.add_argument("--by-distance", action="store_true", help="the same as --kind distance")
    p.set_defaults(func=cmd_calibrate)


def _add_predict_eval_parser(sub: argparse._SubParsersAction) -> None:
    from scenesense_explore.houses import SPLITS

    p = sub.add_parser("predict-eval", help="score the predictor against the running map")
    p.add_argument("--split", choices=[s for s in SPLITS if s != "train"], default="test")
    p.add_argument("--data", type=Path, default=None, help="shards (default runs/data/SPLIT)")
    p.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped model")
    _add_sampling_options(p)
    p.add_argument("--max-samples", type=positive_int, default=None)
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument(
        "--threshold", type=unit_interval, default=0.5, help="occupied from this vote on"
    )
    p.add_argument(
        "--calibrated",
        action="store_true",
        help="threshold the checkpoint's calibrated probability (what the planner reads), "
        "not the raw vote",
    )
    p.add_argument("--out", type=Path, default=Path("experiments/results/predictor"))
    p.set_defaults(func=cmd_predict_eval)


def _add_predict_ablation_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("predict-ablation", help="the paper's three ablations on one test house")
    p.add_argument("--data", type=Path, default=None, help="test shards (default runs/data/test)")
    p.add_argument("--house", default=None, help="shard file name (default: the first)")
    p.add_argument("--checkpoint", type=Path, default=None, help="default: the shipped model")
    p.add_argument(
        "--unconditional",
        type=Path,
        default=None,
        help="for a conditional --checkpoint: the inpainting-only model its "
        "conditioning-off row compares with (default: the shipped model)",
    )
    p.add_argument("--max-samples", type=positive_int, default=48)
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument("--out", type=Path, default=Path("experiments/results/predictor"))
    p.set_defaults(func=cmd_predict_ablation)


def _add_sweep_parser(sub: argparse._SubParsersAction) -> None:
    from scenesense_explore.runners.sweep import BACKENDS

    p = sub.add_parser("sweep", help="houses x seeds x methods x latencies, resumable")
    p.add_argument("config", type=Path, help="a sweep TOML (see experiments/baselines.toml)")
    p.add_argument("--out", type=Path, default=None, help="default runs/sweeps/CONFIG_NAME")
    p.add_argument("--workers", type=positive_int, default=2, help="episodes at a time")
    p.add_argument(
        "--measured-workers",
        type=positive_int,
        default=1,
        help="episodes at a time under measured latency (wall-clock planning time)",
    )
    p.add_argument("--backend", choices=BACKENDS, default=BACKENDS[0])
    p.add_argument("--address", default=None, help="ray: a running cluster (default: local)")
    p.add_argument("--force", action="store_true", help="accept a changed config in --out")
    p.add_argument("--retry-failed", action="store_true", help="run failed episodes again")
    p.add_argument("--no-report", action="store_true", help="skip the report at the end")
    p.set_defaults(func=cmd_sweep)


def _add_report_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="report a sweep folder: report.md, plots, summary.json")
    p.add_argument("results", type=Path, help="the sweep's output folder")
    p.add_argument("--out", type=Path, default=None, help="default: the results folder")
    p.set_defaults(func=cmd_report)


def _add_reproduce_parser(sub: argparse._SubParsersAction) -> None:
    from scenesense_explore.runners.reproduce import DEFAULT_MANIFEST

    p = sub.add_parser(
        "reproduce", help="rerun every published sweep and benchmark and check the figures"
    )
    p.add_argument("--manifest", type=Path, default=DEFAULT_MANIFEST, help="the claims' manifest")
    p.add_argument("--out", type=Path, default=Path("runs/results"), help="a fresh folder")
    p.add_argument("--only", nargs="+", default=(), metavar="NAME", help="these claims only")
    p.add_argument("--quick", action="store_true", help="a few named episodes per sweep (CI)")
    p.add_argument("--workers", type=positive_int, default=2, help="episodes at a time")
    p.add_argument("--no-benchmarks", action="store_true", help="sweeps only")
    p.add_argument(
        "--publish", action="store_true", help="copy the fresh results over the committed ones"
    )
    p.set_defaults(func=cmd_reproduce)


def _add_demo_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the main job on the default test house")
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="output folder")
    p.set_defaults(func=cmd_demo)


# in the order ``--help`` lists them
SUBCOMMAND_PARSERS = (
    _add_house_parser,
    _add_explore_parser,
    _add_compare_parser,
    _add_datagen_parser,
    _add_train_parser,
    _add_calibrate_parser,
    _add_predict_eval_parser,
    _add_predict_ablation_parser,
    _add_sweep_parser,
    _add_report_parser,
    _add_reproduce_parser,
    _add_demo_parser,
)


def build_parser() -> argparse.ArgumentParser:
    """The ``scenesense-explore`` parser: one subparser per command, each from its own
    ``_add_*_parser``."""
    parser = argparse.ArgumentParser(
        prog="scenesense-explore",
        description="Measure whether predicting unseen 3D occupancy makes exploration "
        "faster and safer.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for add in SUBCOMMAND_PARSERS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # the command, to rerun it
    from scenesense_explore.houses import HouseLoadError

    try:
        return int(args.func(args) or 0)
    except (HouseLoadError, ValueError, FileNotFoundError) as exc:
        print(f"scenesense-explore: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
