"""A sweep driver stopped by SIGINT or SIGTERM sent to it alone: it ends its workers (local
processes, Ray and what Ray started), says how to resume, keeps every finished row whole,
and the same command then finishes the sweep without rerunning a row."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from scenesense_explore.runners import sweep
from scenesense_explore.runners.sweep import (
    RESULTS_FILE,
    RUNNERS,
    SweepConfig,
    SweepInterrupted,
    read_rows,
    row_key,
    run_sweep,
)

psutil = pytest.importorskip("psutil")

# 3 seeds x 2 methods of one house, 4 simulated seconds each: a row within seconds, and
# several jobs still to run when it comes
TINY_TOML = """\
time_limit_s = 4.0
seeds = 3
[houses]
seeds = [9]
[[latency]]
name = "zero"
kind = "zero"
[[methods]]
name = "conservative"
[[methods]]
name = "optimistic"
"""
JOBS = 6


def _command(config: Path, out: Path, backend: str) -> list[str]:
    cli = [sys.executable, "-m", "scenesense_explore.cli", "sweep", str(config)]
    return [*cli, "--out", str(out), "--workers", "2", "--backend", backend, "--no-report"]


def _still_running(procs: list, timeout_s: float) -> list:
    """Those of ``procs`` still running after up to ``timeout_s`` (zombies count as ended:
    their reaper may not be this test)."""
    deadline = time.monotonic() + timeout_s
    while True:
        alive = []
        for p in procs:
            try:
                if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                    alive.append(p)
            except psutil.NoSuchProcess:
                pass
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.2)


def _assert_whole_lines(path: Path) -> list[dict]:
    """Every line of a results file is one complete JSON row; returns the rows."""
    text = path.read_text()
    assert text.endswith("\n"), "the last row was cut"
    return [json.loads(line) for line in text.splitlines()]


@pytest.mark.slow
# both signals through Ray (whose init replaces the SIGTERM handler), SIGINT locally (the
# local driver handles SIGTERM with the same handler; only the exit code differs, 143)
@pytest.mark.parametrize(("backend", "sig"), [("local", "INT"), ("ray", "INT"), ("ray", "TERM")])
def test_a_signal_to_the_driver_alone_stops_its_workers_and_the_sweep_resumes(
    tmp_path, backend, sig
):
    if backend == "ray":
        pytest.importorskip("ray")
    signum = getattr(signal, f"SIG{sig}")
    config = tmp_path / "tiny.toml"
    config.write_text(TINY_TOML)
    out = tmp_path / "out"
    command = _command(config, out, backend)
    # SIGINT starts ignored, as in a sweep started with & from a script: kill -INT still
    # stops it
    ignore_int = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if sig == "INT" else None
    proc = subprocess.Popen(
        command,
        start_new_session=True,  # its own group: the signal goes to the driver alone
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        preexec_fn=ignore_int,
    )
    driver = psutil.Process(proc.pid)
    workers: list = []
    try:
        deadline = time.monotonic() + 240
        while not read_rows(out / RESULTS_FILE) and time.monotonic() < deadline:
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            time.sleep(0.1)
        assert read_rows(out / RESULTS_FILE), "no episode finished"
        workers = driver.children(recursive=True)
        assert workers, "the driver has no worker processes"
        t0 = time.monotonic()
        os.kill(proc.pid, signum)
        _, stderr = proc.communicate(timeout=60)
        stopped_s = time.monotonic() - t0
        stderr = stderr.decode()
        assert proc.returncode == 128 + signum, stderr[-2000:]
        assert stopped_s < 20, f"the driver took {stopped_s:.1f} s to stop"
        assert f"interrupted by SIG{sig}" in stderr
        assert "rerun the same command to resume" in stderr
        assert "scenesense-explore sweep " + str(config) in stderr
        survivors = _still_running(workers, timeout_s=10)
        assert not survivors, f"workers outlived the driver: {[p.name() for p in survivors]}"
    finally:
        for p in _still_running(workers, timeout_s=0):
            p.kill()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()

    before = _assert_whole_lines(out / RESULTS_FILE)
    assert 1 <= len(before) < JOBS, "the sweep finished before the signal"
    assert len({row_key(r) for r in before}) == len(before)
    assert all(r["error"] is None for r in before)

    resumed = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    ran = JOBS - len(before)
    assert f"({ran} run now, {len(before)} already done, 0 failed)" in resumed.stdout
    after = _assert_whole_lines(out / RESULTS_FILE)
    assert len(after) == JOBS and after[: len(before)] == before
    assert len({row_key(r) for r in after}) == JOBS


# ---------------------------------------------------------------------- in process, fast
def _fake_runner(signal_before: dict[int, int], wait_s: float = 0.0):
    """A runner that yields one row per job and, before the i-th row, sends itself the
    signal ``signal_before[i]`` and (with ``wait_s``) blocks where a backend waits."""

    def runner(jobs, workers, address):
        for i, job in enumerate(jobs):
            if i in signal_before:
                os.kill(os.getpid(), signal_before[i])
            if wait_s:
                with sweep._interruptible():
                    time.sleep(wait_s)
            job = {k: v for k, v in job.items() if k not in ("code_version", "threads")}
            yield {"job": job, "error": None, "predictor": None}

    return runner


class _Unhandled(Exception):
    """Raised by the handlers these tests put back: a signal the sweep did not handle."""


@pytest.fixture
def own_handlers():
    """Handlers of this test's own for SIGINT and SIGTERM (so that a signal the sweep fails
    to handle cannot end the test run), restored afterwards."""

    def unhandled(signum, frame):
        raise _Unhandled(signum)

    before = {s: signal.signal(s, unhandled) for s in (signal.SIGINT, signal.SIGTERM)}
    yield unhandled
    for s, handler in before.items():
        signal.signal(s, handler)


def test_a_signal_while_a_row_is_written_stops_the_sweep_after_it(
    tmp_path, monkeypatch, own_handlers
):
    config = SweepConfig.from_toml(_write(tmp_path / "tiny.toml"))
    monkeypatch.setitem(RUNNERS, "local", _fake_runner({1: signal.SIGTERM}))
    with pytest.raises(SweepInterrupted) as exc:
        run_sweep(config, tmp_path / "out", progress=False)
    assert exc.value.exit_code == 143 and isinstance(exc.value, KeyboardInterrupt)
    assert len(_assert_whole_lines(tmp_path / "out" / RESULTS_FILE)) == 2  # the one in hand too
    assert signal.getsignal(signal.SIGTERM) is own_handlers  # put back
    assert signal.getsignal(signal.SIGINT) is own_handlers


def test_a_signal_while_the_driver_waits_stops_the_sweep_at_once(
    tmp_path, monkeypatch, own_handlers
):
    config = SweepConfig.from_toml(_write(tmp_path / "tiny.toml"))
    monkeypatch.setitem(RUNNERS, "local", _fake_runner({}, wait_s=30))
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    t0 = time.monotonic()
    timer.start()
    try:
        with pytest.raises(SweepInterrupted) as exc:
            run_sweep(config, tmp_path / "out", progress=False)
    finally:
        timer.cancel()
    assert time.monotonic() - t0 < 10 and exc.value.exit_code == 130
    assert read_rows(tmp_path / "out" / RESULTS_FILE) == []
    assert signal.getsignal(signal.SIGINT) is own_handlers


def test_a_worker_that_dies_without_a_row_becomes_a_failed_row():
    """A local worker killed outright (out of memory, say) is a failed row, not a wait for
    ever: the sweep goes on and --retry-failed runs it again."""
    ctx = sweep.mp.get_context("spawn")
    reader, writer = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=os._exit, args=(3,), daemon=True)
    proc.start()
    writer.close()
    job = {"name": "conservative", "house": 9, "seed": 0, "threads": 1, "code_version": None}
    row = sweep._receive(reader, proc, job)
    assert "worker process ended (3) before returning a row" in row["error"]
    assert row["job"] == {"name": "conservative", "house": 9, "seed": 0}
    assert row["metrics"] is None and not proc.is_alive()


def _write(path: Path) -> Path:
    path.write_text(TINY_TOML)
    return path
