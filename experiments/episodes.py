"""Run many episodes, one process per episode, appending each finished one to a JSONL file so
that an interrupted run resumes where it stopped (OMPL's random stream is seeded once per
process, so every episode gets a fresh one). Shared by the experiment scripts here.

A job is a plain dict: ``house``, ``seed``, ``method``, ``loop`` (``LoopConfig`` fields),
``latency`` (``LatencyModel`` fields), ``time_limit_s`` and optionally ``planner_settings`` and
``prediction`` (``PredictionConfig`` fields). A row holds the job, its metrics, its coverage
every simulated second and the error, if it raised.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import traceback
from collections.abc import Iterable
from pathlib import Path

import numpy as np

LEVELS = (50, 80, 90)
TIME_FIGURES = tuple(f"time_to_{level}_s" for level in LEVELS)
# how the robot moved and how safely: every comparison reports these
MOTION_FIGURES = ("stops", "stop_time_s", "pauses", "pause_time_s", "collisions", "min_clearance_m")


def job_key(job: dict) -> str:
    return json.dumps(job, sort_keys=True)


def run_job(job: dict) -> dict:
    """One episode in this (fresh) process; failures are returned as data."""
    from scenesense_explore.runners import EpisodeConfig, LatencyModel, LoopConfig, run_episode

    try:
        cfg = EpisodeConfig(
            seed=job["seed"],
            method=job["method"],
            planner_settings=job.get("planner_settings", {}),
            loop=LoopConfig(**job.get("loop", {})),
            latency=LatencyModel(**job["latency"]),
            time_limit_s=job["time_limit_s"],
            prediction=job.get("prediction", {}),
        )
        result = run_episode(job["house"], cfg)
        metrics = result.metrics
        metrics.pop("settings")
        return {"job": job, "metrics": metrics, "coverage": coverage_trace(result), "error": None}
    except Exception as exc:  # an episode that raises is recorded, the sweep goes on
        return {"job": job, "metrics": None, "error": f"{exc!r}\n{traceback.format_exc()}"}


def coverage_trace(result, period_s: float = 1.0) -> list[float]:
    """Coverage at every whole ``period_s`` of simulated time, for coverage-over-time plots."""
    traj = result.trajectory()
    times = np.arange(0.0, traj[-1, 0] + 1e-9, period_s)
    idx = np.searchsorted(traj[:, 0], times, side="right") - 1
    return [round(float(c), 4) for c in traj[np.maximum(idx, 0), 4]]


def run_jobs(jobs: Iterable[dict], out: Path, workers: int = 1, desc: str = "episodes") -> list:
    """Run the jobs not yet in ``out`` (JSONL) and return every row for these jobs."""
    from tqdm import tqdm

    jobs = list(jobs)
    out.parent.mkdir(parents=True, exist_ok=True)
    done = {job_key(r["job"]): r for r in read_rows(out)}
    todo = [j for j in jobs if job_key(j) not in done]
    if todo:
        with (
            mp.get_context("spawn").Pool(workers, maxtasksperchild=1) as pool,
            out.open("a") as fh,
        ):
            for row in tqdm(pool.imap_unordered(run_job, todo), total=len(todo), desc=desc):
                fh.write(json.dumps(row) + "\n")
                fh.flush()
                done[job_key(row["job"])] = row
    return [done[job_key(j)] for j in jobs]


def read_rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:  # a line cut by a kill: the episode runs again
                continue
    return rows


def figure(row: dict, key: str) -> float:
    """A per-episode figure; a coverage level never reached counts at the time limit."""
    value = row["metrics"][key]
    if value is None and key.startswith("time_to_"):
        return float(row["job"]["time_limit_s"])
    return float(value)


def mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else float("nan")
