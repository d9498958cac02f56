"""Sweeps: houses x episode seeds x methods x latency models, one process per episode, on
local worker processes or on Ray, appended to a results file as episodes finish so that a killed
sweep resumes where it stopped and ends with the rows an uninterrupted one would have.

A sweep is described by a TOML file (see ``SweepConfig.from_dict`` and
``experiments/baselines.toml``). Every episode becomes a job, a plain JSON-able dict, and every
finished job a row of ``episodes.jsonl`` keyed by (house, seed, method, latency model).

SIGINT or SIGTERM sent to the process running a sweep (the driver) alone stops it cleanly:
it ends the episodes still running (the local backend's processes, the Ray tasks and the
Ray instance it started), keeps every row written so far and raises ``SweepInterrupted``.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import threading
import time
import tomllib
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager, suppress
from dataclasses import asdict, dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.connection import wait as wait_for_connections
from pathlib import Path
from typing import Any

import numpy as np

from scenesense_explore.houses import HOUSE_OPTIONS
from scenesense_explore.runners.latency import LATENCY_KINDS

BACKENDS = ("local", "ray")
RESULTS_FILE = "episodes.jsonl"
CONFIG_FILE = "sweep.json"
# wall-clock figures of this machine: not part of an episode's result
TIMING_PREFIXES = ("planning_ms", "prediction_ms")


class SweepConfigError(ValueError):
    """A sweep config that cannot run, or that differs from the one its folder was made by."""


@dataclass(frozen=True)
class MethodSpec:
    """One method of a sweep: a registered preset (``method``, default the name) with planner
    ``settings``, ``loop`` and ``prediction`` overrides, what it trusts for stopping
    (``stop``: ``trust``, a ``planners.TRUSTS`` name, and ``free_below``, see
    ``EpisodeConfig.stop_free_below``), compared against ``reference`` (default: the
    sweep's)."""

    name: str
    method: str
    planner: str | None = None
    settings: Mapping[str, Any] = field(default_factory=dict)
    loop: Mapping[str, Any] = field(default_factory=dict)
    prediction: Mapping[str, Any] = field(default_factory=dict)
    reference: str | None = None
    stop: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class LatencySpec:
    """How compute becomes simulated time: ``kind`` (``zero``, ``measured``, ``fixed``);
    under ``fixed``, ``planning_s`` per plan and ``prediction_s`` per prediction (seconds;
    None: the method's own ``PredictionConfig.fixed_latency_s``)."""

    name: str
    kind: str
    planning_s: float = 0.1
    prediction_s: float | None = None


@dataclass(frozen=True)
class RegimeSpec:
    """A named robot platform (``[[robot]]``: a ``ROBOT_PRESETS`` name) or sensor
    (``[[sensor]]``: a ``CAMERA_PRESETS`` name) of a sweep, with custom ``values``."""

    name: str
    preset: str
    values: Mapping[str, Any] = field(default_factory=dict)

    def robot(self) -> dict:
        from scenesense_explore.robots import robot_preset

        return robot_preset(self.preset, **self.values).to_dict()

    def camera(self) -> dict:
        from scenesense_explore.sensors import camera_preset

        return asdict(camera_preset(self.preset, **self.values))


def _regimes(entries: Iterable[Mapping[str, Any]], table: str, default: str) -> tuple:
    out = []
    for entry in entries:
        values = dict(entry)
        if "name" not in values:
            raise SweepConfigError(f"every [[{table}]] needs a name")
        name, preset = values.pop("name"), values.pop("preset", default)
        out.append(RegimeSpec(name, preset, values))
    return tuple(out)


def job_condition(job: Mapping) -> str:
    """What a job is compared under: its robot, sensor and latency model names (the
    latency model alone in a sweep without robot or sensor axes)."""
    parts = [job[axis]["name"] for axis in ("robot", "sensor") if axis in job]
    return "_".join([*parts, job.get("latency_model") or "default"])


@dataclass(frozen=True)
class SweepConfig:
    """Houses (procedural seeds or mesh paths) x episode ``seeds`` x ``methods`` x
    ``latencies``, and optionally x ``robots`` x ``sensors`` (regimes: without them every
    job runs the default robot and the episodes' default camera). Seconds."""

    houses: tuple[int | str, ...]
    seeds: tuple[int, ...]
    methods: tuple[MethodSpec, ...]
    latencies: tuple[LatencySpec, ...]
    time_limit_s: float = 300.0
    coverage_target: float = 0.95
    reference: str | None = None  # default: the first method
    loop: Mapping[str, Any] = field(default_factory=dict)  # every method's, under its own
    planner: Mapping[str, Any] = field(default_factory=dict)  # planner settings for all
    house_options: Mapping[str, Any] = field(default_factory=dict)  # for house files
    robots: tuple[RegimeSpec, ...] = ()
    sensors: tuple[RegimeSpec, ...] = ()

    def __post_init__(self) -> None:
        names = [m.name for m in self.methods]
        for what, values in (("method", names), ("latency", [x.name for x in self.latencies])):
            if not values:
                raise SweepConfigError(f"a sweep needs at least one {what}")
            if len(set(values)) != len(values):
                raise SweepConfigError(f"{what} names must be unique, got {values}")
        for what, axis in (("robot", self.robots), ("sensor", self.sensors)):
            values = [r.name for r in axis]
            if len(set(values)) != len(values) or any("_" in v for v in values):
                raise SweepConfigError(f"{what} names must be unique, without '_': {values}")
            for regime in axis:
                try:
                    regime.robot() if what == "robot" else regime.camera()
                except (ValueError, TypeError) as exc:
                    raise SweepConfigError(f"[[{what}]] {regime.name!r}: {exc}") from exc
        if not self.houses or not self.seeds:
            raise SweepConfigError("a sweep needs at least one house and one seed")
        for ref in [self.reference, *(m.reference for m in self.methods)]:
            if ref is not None and ref not in names:
                raise SweepConfigError(f"reference {ref!r} is not a method of the sweep")
        bad = set(self.house_options) - set(HOUSE_OPTIONS)
        if bad:
            raise SweepConfigError(f"unknown house options {sorted(bad)}; known: {HOUSE_OPTIONS}")
        if not (math.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise SweepConfigError(f"time_limit_s must be > 0 seconds, got {self.time_limit_s}")
        if not 0 < self.coverage_target <= 1:
            raise SweepConfigError(f"coverage_target must be in (0, 1], got {self.coverage_target}")
        if any(s < 0 for s in self.seeds):
            raise SweepConfigError(f"episode seeds must be >= 0, got {list(self.seeds)}")
        if any(isinstance(h, int) and h < 0 for h in self.houses):
            raise SweepConfigError("house seeds must be >= 0 (or give house files in paths)")
        for latency in self.latencies:
            if latency.kind not in LATENCY_KINDS:
                raise SweepConfigError(
                    f"latency {latency.name!r}: kind must be one of {LATENCY_KINDS}"
                )
        for job in self.jobs():  # every episode config is valid before anything runs
            try:
                episode_config(job)
            except (ValueError, TypeError, KeyError) as exc:
                raise SweepConfigError(f"method {job['name']!r}: {exc}") from exc

    @property
    def reference_method(self) -> str:
        return self.reference or self.methods[0].name

    def reference_of(self, method: str) -> str:
        spec = next(m for m in self.methods if m.name == method)
        return spec.reference or self.reference_method

    @classmethod
    def from_toml(cls, path: str | Path) -> SweepConfig:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise SweepConfigError(f"cannot read sweep config {path}: {exc}") from exc
        return cls.from_dict(data)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SweepConfig:
        """From the TOML layout::

        time_limit_s = 300          # simulated seconds per episode
        reference = "optimistic"    # paired differences are against this method
        seeds = 3                   # episode seeds 0..2, or a list
        [houses]                    # split + count, seeds = [...], and/or paths = [...]
                                    # (meshes, floor plans), options = {...} (HOUSE_OPTIONS),
                                    # generator = "office" (GENERATORS: the seeds' setting)
        split = "test"
        count = 10
        [loop]                      # LoopConfig fields for every method
        [planner]                   # planner settings for every method
        [[latency]]                 # name, kind, planning_s, prediction_s
        [[methods]]                 # name, method, planner, settings, loop, prediction
        [[robot]]                   # optional: name, preset (ROBOT_PRESETS), custom values
        [[sensor]]                  # optional: name, preset (CAMERA_PRESETS), custom values
        """
        from scenesense_explore.houses import generator_config, seeds_for

        known = {"time_limit_s", "coverage_target", "reference", "seeds", "houses", "loop"}
        known |= {"planner", "latency", "methods", "robot", "sensor"}
        unknown = set(data) - known
        if unknown:
            raise SweepConfigError(f"unknown sweep config keys {sorted(unknown)}")
        spec = dict(data.get("houses", {}))
        options = spec.pop("options", {})
        generator = spec.pop("generator", "default")
        try:
            generator_config(generator)
        except ValueError as exc:
            raise SweepConfigError(f"[houses]: {exc}") from exc
        houses: list[int | str] = []
        if "split" in spec or "count" in spec:
            try:
                houses += seeds_for(spec.pop("split", "test"), int(spec.pop("count", 1)))
            except ValueError as exc:
                raise SweepConfigError(f"[houses]: {exc}") from exc
        houses += [int(s) for s in spec.pop("seeds", [])]
        if generator != "default":  # seeds of another setting are GENERATOR:SEED specs
            houses = [f"{generator}:{s}" for s in houses]
        houses += [str(p) for p in spec.pop("paths", [])]
        if spec:
            raise SweepConfigError(f"unknown [houses] keys {sorted(spec)}")
        seeds = data.get("seeds", 1)
        seeds = tuple(range(seeds)) if isinstance(seeds, int) else tuple(int(s) for s in seeds)
        try:
            methods = tuple(
                MethodSpec(**{"method": m.get("name"), **m}) for m in data.get("methods", [])
            )
            latencies = tuple(LatencySpec(**x) for x in data.get("latency", []))
        except TypeError as exc:
            raise SweepConfigError(f"[[methods]] or [[latency]]: {exc}") from exc
        return cls(
            houses=tuple(houses),
            seeds=seeds,
            methods=methods,
            latencies=latencies,
            time_limit_s=float(data.get("time_limit_s", 300.0)),
            coverage_target=float(data.get("coverage_target", 0.95)),
            reference=data.get("reference"),
            loop=data.get("loop", {}),
            planner=data.get("planner", {}),
            house_options=options,
            robots=_regimes(data.get("robot", []), "robot", "default"),
            sensors=_regimes(data.get("sensor", []), "sensor", "ideal"),
        )

    def to_dict(self) -> dict:
        """The config as plain JSON (what the results folder records; the robot and sensor
        axes only where the sweep has them, so older folders still match their configs)."""
        data = json.loads(json.dumps(asdict(self)))
        for axis in ("robots", "sensors"):
            if not data[axis]:
                del data[axis]
        for method in data["methods"]:
            if not method["stop"]:
                del method["stop"]
        return data

    def jobs(self) -> list[dict]:
        """Every episode of the sweep, conditions (robot, sensor, latency model) outermost so
        each condition's results arrive together."""
        return [
            self._job(house, seed, method, latency, robot, sensor)
            for robot in self.robots or (None,)
            for sensor in self.sensors or (None,)
            for latency in self.latencies
            for house in self.houses
            for seed in self.seeds
            for method in self.methods
        ]

    def conditions(self) -> list[str]:
        """The sweep's conditions in job order (see ``job_condition``)."""
        return list(dict.fromkeys(job_condition(j) for j in self.jobs()))

    def _job(
        self,
        house: int | str,
        seed: int,
        method: MethodSpec,
        latency: LatencySpec,
        robot: RegimeSpec | None = None,
        sensor: RegimeSpec | None = None,
    ) -> dict:
        from scenesense_explore.planners import METHODS

        predicts = method.method in METHODS and (
            METHODS[method.method].prediction is not None or bool(method.prediction)
        )
        prediction = dict(method.prediction) if predicts else {}
        if predicts and latency.kind == "fixed" and latency.prediction_s is not None:
            prediction = {"fixed_latency_s": latency.prediction_s, **prediction}
        job = {
            "name": method.name,
            "house": house,
            "seed": seed,
            "method": method.method,
            "planner": method.planner,
            "planner_settings": _merge(self.planner, method.settings),
            "loop": {**self.loop, **method.loop},
            "latency_model": latency.name,
            "latency": {"kind": latency.kind, "fixed_s": latency.planning_s},
            "prediction": prediction,
            "time_limit_s": self.time_limit_s,
            "coverage_target": self.coverage_target,
            "house_options": dict(self.house_options) if isinstance(house, str) else {},
        }
        if method.stop:  # only where set: older sweeps keep their job keys
            job["stop"] = dict(method.stop)
        if robot is not None:  # only with a robot axis: older sweeps keep their job keys
            job["robot"] = {"name": robot.name, "spec": robot.robot()}
        if sensor is not None:
            job["sensor"] = {"name": sensor.name, "camera": sensor.camera()}
        return job


def _merge(base: Mapping, over: Mapping) -> dict:
    """``over`` on top of ``base``, nested tables merged key by key."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


# ---------------------------------------------------------------------- one episode
def job_key(job: Mapping) -> str:
    """The identity of a job: every setting (two jobs with one key are the same episode)."""
    return json.dumps(job, sort_keys=True)


def row_key(row: Mapping) -> tuple:
    """(house, seed, method, condition) of a results row (``job_condition``)."""
    job = row["job"]
    return (job["house"], job["seed"], job.get("name", job["method"]), job_condition(job))


def episode_config(job: Mapping):
    from scenesense_explore.runners.episode import EpisodeConfig, LoopConfig
    from scenesense_explore.runners.latency import LatencyModel

    loop = {k: tuple(v) if isinstance(v, list) else v for k, v in job.get("loop", {}).items()}
    regime: dict[str, Any] = {}
    if "robot" in job:
        from scenesense_explore.robots import RobotSpec

        regime["robot"] = RobotSpec(**job["robot"]["spec"])
    if "sensor" in job:
        from scenesense_explore.sensors import CameraConfig

        regime["camera"] = CameraConfig(**job["sensor"]["camera"])
    stop = job.get("stop", {})
    unknown = set(stop) - {"trust", "free_below"}
    if unknown:
        raise ValueError(f"a method's stop table takes trust and free_below, not {sorted(unknown)}")
    if "trust" in stop:
        regime["stop_trust"] = stop["trust"]
    if "free_below" in stop:
        regime["stop_free_below"] = float(stop["free_below"])
    return EpisodeConfig(
        seed=job["seed"],
        method=job["method"],
        planner=job.get("planner"),
        planner_settings=job.get("planner_settings", {}),
        loop=LoopConfig(**loop),
        latency=LatencyModel(**job["latency"]),
        time_limit_s=job["time_limit_s"],
        coverage_target=job.get("coverage_target", EpisodeConfig.coverage_target),
        prediction=job.get("prediction", {}),
        **regime,
    )


def job_predictor(job: Mapping) -> str | None:
    """The fingerprint of the diffusion checkpoint a job predicts with (None: it uses none)."""
    from scenesense_explore.runners.prediction import predictor_fingerprint

    return predictor_fingerprint(episode_config(job).prediction_config())


def limit_threads(threads: int | None) -> int | None:
    """Cap this process's numeric threads (torch, OpenMP, BLAS) at ``threads``: episodes
    that run side by side would otherwise each start a thread per core and slow each other
    down several times over (two diffusion episodes on two cores: about 4x per prediction)."""
    if threads is None:
        return None
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[name] = str(threads)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(threads)
    return threads


def run_job(job: Mapping) -> dict:
    """One episode, in a fresh process (OMPL seeds its random stream once per process).
    An episode that raises becomes a row with its error and traceback."""
    from scenesense_explore.houses import make_house
    from scenesense_explore.runners.episode import run_episode

    t0 = time.perf_counter()
    job = dict(job)
    row: dict[str, Any] = {"job": job, "code_version": job.pop("code_version", None)}
    row["threads"] = limit_threads(job.pop("threads", None))
    row["predictor"] = None
    try:
        row["predictor"] = job_predictor(job)
        house = make_house(job["house"], **job.get("house_options", {}))
        result = run_episode(house, episode_config(job))
        metrics = dict(result.metrics)
        metrics.pop("settings")
        timing = {k: metrics.pop(k) for k in list(metrics) if k.startswith(TIMING_PREFIXES)}
        row.update(metrics=metrics, timing=timing, **coverage_traces(result))
        row.update(error=None, traceback=None)
    except Exception as exc:  # failures are data: the sweep goes on
        row.update(metrics=None, coverage=None, timing={}, error=repr(exc))
        row["traceback"] = traceback.format_exc()
    row["timing"]["wall_s"] = round(time.perf_counter() - t0, 3)
    return row


def coverage_traces(result, period_s: float = 1.0) -> dict[str, list[float]]:
    """3-D ``coverage`` and 2-D ``area_coverage`` at every whole ``period_s`` of simulated
    time, for coverage-over-time plots."""
    rec = result.recorder
    t = np.array(rec.time_s)
    times = np.arange(0.0, t[-1] + 1e-9, period_s)
    idx = np.maximum(np.searchsorted(t, times, side="right") - 1, 0)
    return {
        key: [round(float(c), 4) for c in np.array(getattr(rec, key))[idx]]
        for key in ("coverage", "area_coverage")
    }


# ---------------------------------------------------------------------- results file
def read_rows(path: Path) -> list[dict]:
    """Every complete row of a results file (a line cut by a kill is skipped)."""
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return rows


def append_row(path: Path, row: Mapping) -> None:
    """Append one row as one write of one line, flushed to disk before returning."""
    data = (json.dumps(row) + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)


def drop_partial_line(path: Path) -> None:
    """Cut a last line left half-written by a kill, so the next row starts on its own line."""
    if not path.exists() or path.stat().st_size == 0:
        return
    data = path.read_bytes()
    if not data.endswith(b"\n"):
        with path.open("r+b") as fh:
            fh.truncate(data.rfind(b"\n") + 1)


def latest_rows(rows: Iterable[Mapping]) -> dict[str, dict]:
    """The last row of every job (a retried failure replaces the failed row)."""
    return {job_key(r["job"]): dict(r) for r in rows}


def code_version() -> dict:
    """The package version and, in a git checkout, the commit and whether it had edits."""
    from scenesense_explore import __version__

    here = Path(__file__).resolve().parents[1]  # the package: its edits make a run dirty
    version: dict[str, Any] = {"package": __version__, "commit": None, "dirty": None}
    try:
        commit = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5
        )
        if commit.returncode == 0:
            status = subprocess.run(
                ["git", "-C", str(here), "status", "--porcelain", "--", "."],
                capture_output=True,
                text=True,
                timeout=5,
            )
            version.update(commit=commit.stdout.strip(), dirty=bool(status.stdout.strip()))
    except (OSError, subprocess.SubprocessError):
        pass
    return version


# ---------------------------------------------------------------------- stopping
class SweepInterrupted(KeyboardInterrupt):
    """The sweep driver got SIGINT or SIGTERM: its episodes were stopped and every finished
    row is in the results file. A KeyboardInterrupt, so that code that handles Ctrl-C
    handles it."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        """The shell's code for a process ended by the signal: 130 for SIGINT, 143 for
        SIGTERM."""
        return 128 + self.signum


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class _Stop:
    """The signals a running sweep has received. The handler raises ``SweepInterrupted``
    only while the driver waits for an episode (``waiting``); anywhere else (a row being
    written, a worker starting) it records the signal, and the next ``check`` raises, so
    that a row is never cut in two and no worker starts unseen. Later signals, while the
    workers are being stopped, are ignored."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.waiting = False
        self.late_rows: list[dict] = []  # rows finished as the stop came, still to write

    def handle(self, signum: int, frame: object) -> None:
        if self.signum is not None:
            return
        self.signum = signum
        if self.waiting:
            raise SweepInterrupted(signum)

    def check(self) -> None:
        if self.signum is not None:
            raise SweepInterrupted(self.signum)

    def install(self) -> None:
        """(Re)install the handler: ``ray.init`` replaces the SIGTERM one."""
        if threading.current_thread() is threading.main_thread():
            for signum in STOP_SIGNALS:
                signal.signal(signum, self.handle)


_active_stop: _Stop | None = None  # the stop of the sweep running in this process


@contextmanager
def stop_on_signals() -> Iterator[_Stop]:
    """SIGINT and SIGTERM become a clean stop of the sweep run inside (see ``_Stop``); the
    previous handlers come back afterwards. SIGINT is handled even where the process
    inherited it ignored (a sweep started with ``&`` from a script), so ``kill -INT`` stops
    it as Ctrl-C stops one in a terminal. Outside the main thread signals cannot be
    handled, and nothing is installed."""
    global _active_stop
    stop, outer = _Stop(), _active_stop
    main = threading.current_thread() is threading.main_thread()
    previous = {s: signal.getsignal(s) for s in STOP_SIGNALS} if main else {}
    _active_stop = stop
    try:
        stop.install()
        yield stop
    finally:
        _active_stop = outer
        for signum, handler in previous.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)


@contextmanager
def _interruptible() -> Iterator[None]:
    """Where the driver blocks waiting for episodes: a stop signal raises at once."""
    stop = _active_stop
    if stop is None:
        yield
        return
    stop.check()
    stop.waiting = True
    try:
        stop.check()  # a signal between the first check and ``waiting``
        yield
    except KeyboardInterrupt as exc:
        if stop.signum is None or isinstance(exc, SweepInterrupted):
            raise
        raise SweepInterrupted(stop.signum) from None  # ray.wait raises a bare one instead
    finally:
        stop.waiting = False


def _stopping() -> bool:
    return _active_stop is not None and _active_stop.signum is not None


def _keep_late_row(row: dict) -> None:
    """A row that finished as the sweep was being stopped: ``run_sweep`` writes it."""
    if _active_stop is not None:
        _active_stop.late_rows.append(row)


# ---------------------------------------------------------------------- backends
def _episode_process(job: Mapping, conn: Connection) -> None:
    """A local worker: run one job and send its row back. SIGINT is ignored, so that Ctrl-C
    in a terminal (sent to the whole process group) leaves the stop to the driver, which
    ends its workers itself."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    conn.send(run_job(job))
    conn.close()


def _lost_row(job: Mapping, exitcode: int | None) -> dict:
    """The row of a worker that ended without sending one (killed, out of memory)."""
    job = dict(job)
    how = f"by signal {-exitcode}" if exitcode is not None and exitcode < 0 else exitcode
    error = f"the episode's worker process ended ({how}) before returning a row"
    return {
        "job": job,
        "code_version": job.pop("code_version", None),
        "threads": job.pop("threads", None),
        "predictor": None,
        "metrics": None,
        "coverage": None,
        "timing": {},
        "error": error,
        "traceback": None,
    }


def _receive(conn: Connection, proc: mp.process.BaseProcess, job: Mapping) -> dict:
    """The row a finished worker sent (or a failed row if it sent none); reaps it."""
    try:
        row = conn.recv()
    except (EOFError, OSError):
        row = None
    conn.close()
    proc.join(timeout=10)  # it exits once the row is sent
    if proc.is_alive():
        proc.kill()
        proc.join()
    return row if row is not None else _lost_row(job, proc.exitcode)


def _end_processes(procs: Iterable[mp.process.BaseProcess], grace_s: float = 5.0) -> None:
    """SIGTERM to each live process, then SIGKILL to those still alive after ``grace_s``."""
    procs = [p for p in procs if p.pid is not None and p.exitcode is None]
    for p in procs:
        p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        p.join(timeout=max(0.0, deadline - time.monotonic()))
        if p.exitcode is None:
            p.kill()
            p.join()


def run_local(jobs: list[dict], workers: int, address: str | None) -> Iterator[dict]:
    """A fresh spawn process per episode, at most ``workers`` at a time, each sending its
    row back through a pipe. Rows come as episodes finish. Stopped early (a stop signal,
    an error, the caller closing the generator), it ends the episodes still running; on a
    stop signal the rows of those that had just finished are kept."""
    if address is not None:
        raise SweepConfigError("--address is for the ray backend")
    share = max(1, (os.cpu_count() or 1) // workers)  # each episode's numeric threads
    queue = [{**job, "threads": share} for job in jobs]
    queue.reverse()  # popped from the end: in job order
    ctx = mp.get_context("spawn")
    running: dict[Connection, tuple[mp.process.BaseProcess, dict]] = {}
    try:
        while queue or running:
            while queue and len(running) < workers:
                job = queue.pop()
                reader, writer = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_episode_process, args=(job, writer), daemon=True)
                running[reader] = (proc, job)
                proc.start()
                writer.close()
            with _interruptible():
                ready = wait_for_connections(list(running))
            reader = ready[0]  # one at a time: the others are still ready next time
            yield _receive(reader, *running.pop(reader))
    finally:
        for reader in running:
            if _stopping() and reader.poll():  # finished as the stop came: keep its row
                # (none from one that ended without a row: the signal reached it too)
                with suppress(EOFError, OSError):
                    _keep_late_row(reader.recv())
            reader.close()
        _end_processes(proc for proc, _ in running.values())


def run_ray(jobs: list[dict], workers: int, address: str | None) -> Iterator[dict]:
    """Ray tasks, each in a fresh worker process (``max_calls=1``), at most ``workers`` in
    flight; on ``address`` (a running cluster) or a local Ray instance of ``workers`` CPUs.
    Stopped early, it cancels the tasks in flight (keeping, on a stop signal, those that had
    just finished) and shuts down the Ray instance it started."""
    try:
        import ray
    except ImportError as exc:
        raise SweepConfigError(
            "the ray backend needs Ray: pip install -e '.[ray]' (make install does)"
        ) from exc
    import logging

    started = not ray.is_initialized()
    try:
        if started:
            ray.init(
                address=address,
                num_cpus=None if address else workers,
                include_dashboard=False,
                log_to_driver=False,
                logging_level=logging.WARNING,
                configure_logging=False,
            )
            if _active_stop is not None:
                _active_stop.install()  # ray.init sets its own SIGTERM handler
        task = ray.remote(num_cpus=1, max_calls=1)(run_job)
        queue, in_flight = list(jobs), []
        try:
            while queue or in_flight:
                while queue and len(in_flight) < workers:
                    in_flight.append(task.remote({**queue.pop(0), "threads": 1}))  # num_cpus=1
                with _interruptible():
                    done, in_flight = ray.wait(in_flight, num_returns=1)
                yield ray.get(done[0])
        finally:
            if _stopping() and in_flight:  # keep the rows of tasks finished as the stop came
                done, in_flight = ray.wait(in_flight, num_returns=len(in_flight), timeout=0)
                for ref in done:
                    with suppress(Exception):  # a task that failed in Ray itself reruns
                        _keep_late_row(ray.get(ref))
            for ref in in_flight:  # stopped early: end what is still running
                ray.cancel(ref, force=True)
    finally:
        if started:
            ray.shutdown()


# backend name -> (jobs, workers, address) -> rows as episodes finish
RUNNERS: dict[str, Callable[[list[dict], int, str | None], Iterator[dict]]] = {
    "local": run_local,
    "ray": run_ray,
}


# ---------------------------------------------------------------------- the sweep
@dataclass
class SweepOutcome:
    rows: list[dict]  # one per job of the config, in config order
    ran: int  # episodes run by this call
    failed: int  # rows with an error, of all rows

    @property
    def skipped(self) -> int:
        return len(self.rows) - self.ran


def prepare_folder(config: SweepConfig, out: Path, force: bool = False) -> Path:
    """Record ``config`` in ``out`` (or check it is the one recorded); the results path."""
    out.mkdir(parents=True, exist_ok=True)
    recorded, current = out / CONFIG_FILE, config.to_dict()
    if recorded.exists() and not force:
        before = json.loads(recorded.read_text())
        if before != current:
            changed = sorted(
                k for k in set(before) | set(current) if before.get(k) != current.get(k)
            )
            raise SweepConfigError(
                f"{out} holds a sweep with a different config (changed: {', '.join(changed)}); "
                "use another output folder, or --force to keep the rows of jobs that are "
                "unchanged and run the new config"
            )
    recorded.write_text(json.dumps(current, indent=2))
    results = out / RESULTS_FILE
    drop_partial_line(results)
    return results


def run_sweep(
    config: SweepConfig,
    out: str | Path,
    backend: str = "local",
    workers: int = 2,
    address: str | None = None,
    force: bool = False,
    retry_failed: bool = False,
    progress: bool = True,
    measured_workers: int = 1,
) -> SweepOutcome:
    """Run the jobs of ``config`` not yet in ``out``'s results file; every finished episode
    is appended as it arrives. Jobs under ``measured`` latency (charged at this machine's
    wall clock) run ``measured_workers`` at a time, after the others, so that parallel
    episodes do not slow each other's planning. Returns the rows of every job of the config.

    SIGINT or SIGTERM (to this process alone or to its group) ends the episodes still
    running and raises ``SweepInterrupted`` once every finished row is written; run again,
    the sweep resumes."""
    from tqdm import tqdm

    if backend not in BACKENDS:
        raise SweepConfigError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if workers < 1 or measured_workers < 1:
        raise SweepConfigError("--workers and --measured-workers must be >= 1")
    results = prepare_folder(config, Path(out), force)
    done = latest_rows(read_rows(results))
    if retry_failed:
        done = {k: r for k, r in done.items() if r["error"] is None}
    jobs = config.jobs()
    todo = [j for j in jobs if job_key(j) not in done or _stale(done[job_key(j)], j)]
    version = code_version()
    rerun = {job_key(j) for j in todo}
    failed = sum(done[k]["error"] is not None for k in map(job_key, jobs) if k not in rerun)
    passes = [
        ([j for j in todo if j["latency"]["kind"] != "measured"], workers),
        ([j for j in todo if j["latency"]["kind"] == "measured"], measured_workers),
    ]
    bar = tqdm(total=len(todo), desc=f"sweep ({backend})", unit="ep", disable=not progress)
    bar.set_postfix(failed=failed, skipped=len(jobs) - len(todo))

    def record(row: dict) -> None:
        nonlocal failed
        append_row(results, row)
        done[job_key(row["job"])] = row
        failed += row["error"] is not None
        bar.update(1)
        bar.set_postfix(failed=failed, skipped=len(jobs) - len(todo))

    with stop_on_signals() as stop:
        try:
            for batch, n in passes:
                if not batch:
                    continue
                tagged = [{**j, "code_version": version} for j in batch]
                rows = iter(RUNNERS[backend](tagged, n, address))
                try:
                    for row in rows:
                        record(row)
                        stop.check()  # a signal that came while the row was written
                finally:  # stops the backend's workers now, not when garbage collected
                    getattr(rows, "close", lambda: None)()
        except SweepInterrupted:
            for row in stop.late_rows:
                record(row)
            raise
        finally:
            bar.close()
    return SweepOutcome([done[job_key(j)] for j in jobs], len(todo), failed)


def _stale(row: Mapping, job: Mapping) -> bool:
    """A row made with other predictor weights than the job would use now (or before rows
    recorded them): its episode would not be the same, so it runs again."""
    current = job_predictor(job)
    return current is not None and row.get("predictor") != current


def load_results(folder: str | Path) -> tuple[SweepConfig, list[dict]]:
    """A sweep folder's config and the latest row of each of its jobs, in config order."""
    folder = Path(folder)
    recorded = folder / CONFIG_FILE
    if not recorded.exists():
        raise SweepConfigError(f"{folder} is not a sweep folder (no {CONFIG_FILE})")
    data = json.loads(recorded.read_text())
    config = SweepConfig(
        houses=tuple(data["houses"]),
        seeds=tuple(data["seeds"]),
        methods=tuple(MethodSpec(**m) for m in data["methods"]),
        latencies=tuple(LatencySpec(**x) for x in data["latencies"]),
        **{k: data[k] for k in ("time_limit_s", "coverage_target", "reference", "loop")},
        **{k: data[k] for k in ("planner", "house_options")},
        robots=tuple(RegimeSpec(**r) for r in data.get("robots", [])),
        sensors=tuple(RegimeSpec(**r) for r in data.get("sensors", [])),
    )
    done = latest_rows(read_rows(folder / RESULTS_FILE))
    return config, [done[job_key(j)] for j in config.jobs() if job_key(j) in done]
