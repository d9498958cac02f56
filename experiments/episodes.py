"""The experiment scripts' episodes: lists of jobs (see ``scenesense_explore.runners.sweep``)
run one process each and appended to a JSONL file as they finish, so an interrupted run
resumes where it stopped. New experiments are sweep configs (``scenesense-explore sweep``);
these helpers keep the older scripts reproducible.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from scenesense_explore.runners.sweep import (
    RUNNERS,
    append_row,
    drop_partial_line,
    job_key,
    latest_rows,
    read_rows,
)
from scenesense_explore.runners.sweep_report import episode_value

LEVELS = (50, 80, 90)
TIME_FIGURES = tuple(f"time_to_{level}_s" for level in LEVELS)
# how the robot moved and how safely: every comparison reports these
MOTION_FIGURES = ("stops", "stop_time_s", "pauses", "pause_time_s", "collisions", "min_clearance_m")


def run_jobs(jobs: Iterable[dict], out: Path, workers: int = 1, desc: str = "episodes") -> list:
    """Run the jobs not yet in ``out`` (JSONL) and return every row for these jobs."""
    from tqdm import tqdm

    jobs = list(jobs)
    out.parent.mkdir(parents=True, exist_ok=True)
    drop_partial_line(out)
    done = latest_rows(read_rows(out))
    todo = [j for j in jobs if job_key(j) not in done]
    for row in tqdm(RUNNERS["local"](todo, workers, None), total=len(todo), desc=desc):
        append_row(out, row)
        done[job_key(row["job"])] = row
    return [done[job_key(j)] for j in jobs]


def figure(row: dict, key: str) -> float:
    """A per-episode figure; a coverage level never reached counts at the time limit."""
    return episode_value(row, key, row["job"]["time_limit_s"])


def mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else float("nan")
