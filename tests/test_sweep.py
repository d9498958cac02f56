"""Sweeps (config, results file, resume after a kill, both backends), their report, and videos."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from scenesense_explore.runners.sweep import (
    CONFIG_FILE,
    RESULTS_FILE,
    RUNNERS,
    SweepConfig,
    SweepConfigError,
    append_row,
    drop_partial_line,
    job_key,
    job_predictor,
    limit_threads,
    prepare_folder,
    read_rows,
    row_key,
    run_sweep,
)
from scenesense_explore.runners.sweep_report import write_report

TINY = {
    "time_limit_s": 4.0,
    "seeds": 2,
    "houses": {"seeds": [9]},
    "latency": [{"name": "zero", "kind": "zero"}],
    "methods": [
        {"name": "conservative"},
        {"name": "optimistic-rh", "method": "optimistic", "loop": {"kind": "receding_horizon"}},
    ],
}


def write_toml(path: Path, data: dict) -> Path:
    """A minimal TOML writer for the flat configs of these tests."""

    def value(v):
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return json.dumps(v)

    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, dict | list)]
    lines += [f"{k} = {value(v)}" for k, v in data.items() if isinstance(v, dict)]
    for table in ("latency", "methods"):
        for entry in data.get(table, []):
            lines += [f"[[{table}]]", *(f"{k} = {value(v)}" for k, v in entry.items())]
    lines = [ln for ln in lines if not ln.startswith(("latency =", "methods ="))]
    path.write_text("\n".join(lines) + "\n")
    return path


def comparable(rows: list[dict]) -> dict:
    """Rows keyed by (house, seed, method, latency), timing fields aside."""
    return {
        row_key(r): (r["job"], r["metrics"], r["coverage"], r["error"])
        for r in rows
        if r["error"] is None
    }


# ---------------------------------------------------------------------- config
def test_config_jobs_and_settings():
    data = {
        **TINY,
        "planner": {"ompl": {"planner": "BITstar", "iterations": 500}},
        "latency": [{"name": "fixed", "kind": "fixed", "planning_s": 0.1, "prediction_s": 0.5}],
        "methods": [
            {"name": "conservative", "settings": {"ompl": {"iterations": 800}}},
            {"name": "oracle"},
        ],
    }
    config = SweepConfig.from_dict(data)
    jobs = config.jobs()
    assert len(jobs) == 1 * 2 * 2 * 1
    by_name = {j["name"]: j for j in jobs if j["seed"] == 0}
    assert by_name["conservative"]["planner_settings"]["ompl"] == {
        "planner": "BITstar",
        "iterations": 800,
    }
    assert by_name["conservative"]["prediction"] == {}  # a baseline never gets a prediction
    assert by_name["oracle"]["prediction"] == {"fixed_latency_s": 0.5}
    assert by_name["oracle"]["latency"] == {"kind": "fixed", "fixed_s": 0.1}
    assert config.reference_of("oracle") == "conservative"
    assert SweepConfig.from_dict({**data, "houses": {"split": "val", "count": 3}}).houses == (
        8,
        18,
        28,
    )


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"colour": 1}, "unknown sweep config keys"),
        ({"methods": [{"name": "nope"}]}, "method 'nope'"),
        ({"methods": [{"name": "conservative"}, {"name": "conservative"}]}, "unique"),
        ({"reference": "optimistic"}, "reference 'optimistic'"),
        ({"latency": [{"name": "z", "kind": "slow"}]}, "kind must be one of"),
        ({"latency": []}, "at least one latency"),
        ({"houses": {"split": "nope", "count": 1}}, "houses"),
        ({"houses": {"seed": [1]}}, "unknown [houses] keys"),
        ({"methods": [{"name": "conservative", "loop": {"kind": "sideways"}}]}, "loop must be"),
        ({"methods": [{"name": "conservative", "colour": 1}]}, "methods"),
    ],
)
def test_bad_configs_are_refused_clearly(change, message):
    with pytest.raises(SweepConfigError, match=message.replace("[", r"\[")):
        SweepConfig.from_dict({**TINY, **change})


def test_the_shipped_sweep_configs_load():
    root = Path(__file__).parent.parent
    config = SweepConfig.from_toml(root / "experiments" / "baselines.toml")
    assert len(config.jobs()) == 10 * 3 * 4 * 2
    assert config.reference_of("optimistic-rh") == "optimistic"


SWEEP_CONFIGS = sorted(
    path
    for path in (Path(__file__).parent.parent / "experiments").glob("*.toml")
    # experiments/headline.py's own format, and the manifest of published results
    if path.name not in ("headline.toml", "published.toml")
)


@pytest.mark.parametrize("path", SWEEP_CONFIGS, ids=lambda path: path.name)
def test_every_experiment_sweep_config_loads(path):
    """Each committed sweep config still parses under today's code, so its command reruns."""
    config = SweepConfig.from_toml(path)
    assert config.jobs()


# ---------------------------------------------------------------------- results file
def test_results_file_survives_a_cut_line(tmp_path):
    path = tmp_path / RESULTS_FILE
    for i in range(3):
        append_row(path, {"job": {"i": i}, "error": None})
    with path.open("a") as fh:
        fh.write('{"job": {"i": 3}, "err')  # a kill in the middle of a write
    assert [r["job"]["i"] for r in read_rows(path)] == [0, 1, 2]
    drop_partial_line(path)
    append_row(path, {"job": {"i": 4}, "error": None})
    assert [r["job"]["i"] for r in read_rows(path)] == [0, 1, 2, 4]


def test_changed_config_is_refused_unless_forced(tmp_path):
    prepare_folder(SweepConfig.from_dict(TINY), tmp_path)
    changed = SweepConfig.from_dict({**TINY, "time_limit_s": 5.0})
    with pytest.raises(SweepConfigError, match=r"different config \(changed: time_limit_s\)"):
        prepare_folder(changed, tmp_path)
    prepare_folder(changed, tmp_path, force=True)
    assert json.loads((tmp_path / CONFIG_FILE).read_text())["time_limit_s"] == 5.0


@pytest.mark.slow
def test_a_failing_episode_is_recorded_and_the_sweep_goes_on(tmp_path):
    data = {
        **TINY,
        "seeds": 1,
        "time_limit_s": 2.0,
        "houses": {"seeds": [9], "paths": [str(tmp_path / "missing.ply")]},
        "methods": [{"name": "conservative"}],
    }
    outcome = run_sweep(SweepConfig.from_dict(data), tmp_path / "out", workers=1, progress=False)
    assert outcome.ran == 2 and outcome.failed == 1
    good, bad = outcome.rows
    assert good["error"] is None and good["metrics"]["sim_time_s"] > 0
    assert "missing.ply" in bad["error"] and "Traceback" in bad["traceback"]
    assert bad["code_version"]["package"]
    again = run_sweep(SweepConfig.from_dict(data), tmp_path / "out", workers=1, progress=False)
    assert again.ran == 0 and again.failed == 1  # done is done; --retry-failed reruns it
    report = write_report(tmp_path / "out")[0].read_text()
    assert "## Failed episodes" in report and "missing.ply" in report


def test_rows_made_with_other_predictor_weights_run_again(tmp_path, monkeypatch):
    from scenesense_explore.predictor import DEFAULT_WEIGHTS
    from scenesense_explore.predictor.checkpoint import fingerprint

    data = {**TINY, "seeds": 1, "methods": [{"name": "conservative"}, {"name": "scenesense"}]}
    config = SweepConfig.from_dict(data)
    baseline, diffusion = config.jobs()
    shipped = fingerprint(DEFAULT_WEIGHTS)
    assert job_predictor(baseline) is None and job_predictor(diffusion) == shipped
    other = {**data, "methods": [{"name": "scenesense", "prediction": {"checkpoint": "nope"}}]}
    with pytest.raises(FileNotFoundError, match="nope"):
        job_predictor(SweepConfig.from_dict(other).jobs()[0])

    ran: list[str] = []

    def fake_runner(jobs, workers, address):
        for job in jobs:
            ran.append(job["name"])
            yield {
                "job": {k: v for k, v in job.items() if k not in ("code_version", "threads")},
                "error": None,
                "predictor": job_predictor(job),
            }

    monkeypatch.setitem(RUNNERS, "local", fake_runner)
    out = tmp_path / "out"
    prepare_folder(config, out)
    for job, weights in ((baseline, None), (diffusion, "0123456789abcdef")):
        append_row(out / RESULTS_FILE, {"job": job, "error": None, "predictor": weights})
    outcome = run_sweep(config, out, progress=False)
    assert ran == ["scenesense"] and outcome.ran == 1
    assert {job_key(r["job"]): r["predictor"] for r in outcome.rows}[job_key(diffusion)] == shipped
    assert run_sweep(config, out, progress=False).ran == 0  # now up to date
    assert ran == ["scenesense"]


def test_episodes_side_by_side_each_get_their_share_of_the_cores(monkeypatch):
    torch = pytest.importorskip("torch")
    before = torch.get_num_threads()
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        monkeypatch.delenv(name, raising=False)
    try:
        assert limit_threads(None) is None and "OMP_NUM_THREADS" not in os.environ
        assert limit_threads(1) == 1
        assert torch.get_num_threads() == 1 and os.environ["OMP_NUM_THREADS"] == "1"
    finally:
        torch.set_num_threads(before)


# ---------------------------------------------------------------------- kill and resume
def _sweep_command(config: Path, out: Path, backend: str) -> list[str]:
    cli = [sys.executable, "-m", "scenesense_explore.cli", "sweep", str(config)]
    return [*cli, "--out", str(out), "--workers", "2", "--backend", backend, "--no-report"]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("backend", "sig"),
    [
        ("local", "KILL"),
        ("local", "INT"),  # Ctrl-C in a terminal signals the whole group
        # a hard kill resumes the same way under Ray (the driver appends the rows); kill -INT
        # or -TERM to the driver alone: tests/test_sweep_signals.py, both backends
    ],
)
def test_kill_and_resume_equals_an_uninterrupted_sweep(tmp_path, backend, sig):
    config = write_toml(tmp_path / "tiny.toml", TINY)
    reference = run_sweep(SweepConfig.from_toml(config), tmp_path / "ref", progress=False)
    assert reference.failed == 0 and len(reference.rows) == 4
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        _sweep_command(config, out, backend),
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        # a test run in the background of a non-interactive shell inherits SIGINT ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while not read_rows(out / RESULTS_FILE) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert read_rows(out / RESULTS_FILE), "no episode finished before the kill"
    os.killpg(proc.pid, getattr(signal, f"SIG{sig}"))
    proc.wait(timeout=60)
    if sig == "INT":
        assert proc.returncode == 130 and b"rerun the same command" in proc.stderr.read()
    time.sleep(0.5)
    os.killpg(proc.pid, signal.SIGKILL) if _group_alive(proc.pid) else None
    done_before = len(read_rows(out / RESULTS_FILE))
    assert done_before < 4, "the sweep finished before it was killed"
    resumed = subprocess.run(_sweep_command(config, out, backend), capture_output=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr.decode()[-2000:]
    rows = read_rows(out / RESULTS_FILE)
    assert len(rows) == 4  # nothing ran twice, nothing was lost
    assert comparable(rows) == comparable(reference.rows)


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False


# ---------------------------------------------------------------------- report
def _fake_row(name: str, seed: int, t90: float | None, stops: int) -> dict:
    metrics = {
        "time_to_50_s": 5.0,
        "time_to_80_s": 8.0 if t90 else None,
        "time_to_90_s": t90,
        "stops": stops,
        "stop_time_s": 1.5 * stops,
        "pauses": 0,
        "pause_time_s": 0.0,
        "collisions": 0,
        "path_length_m": 10.0,
    }
    job = {"name": name, "house": 9, "seed": seed, "method": name, "latency_model": "zero"}
    return {
        "job": job,
        "metrics": metrics,
        "coverage": [0.1, 0.5, 0.9],
        "timing": {"planning_ms_median": 12.0},
        "error": None,
        "code_version": {"package": "test"},
    }


def test_report_intervals_match_a_hand_computed_case(tmp_path):
    """Two episodes per method. The mean of two values a, b resamples to a, (a + b) / 2 or
    b with probabilities 1/4, 1/2, 1/4, so the 95 % percentile interval is [a, b]; a
    constant difference has a zero-width interval."""
    data = {**TINY, "time_limit_s": 30.0}
    data["methods"] = [{"name": "conservative"}, {"name": "optimistic"}]
    config = SweepConfig.from_dict(data)
    results = prepare_folder(config, tmp_path)
    rows = [
        _fake_row("conservative", 0, 10.0, 2),
        _fake_row("conservative", 1, 20.0, 4),
        _fake_row("optimistic", 0, 12.0, 3),
        _fake_row("optimistic", 1, None, 5),  # never reached 90 %: counts at 30 s
    ]
    for row in rows:
        job = next(
            j
            for j in config.jobs()
            if (j["name"], j["seed"]) == (row["job"]["name"], row["job"]["seed"])
        )
        append_row(results, {**row, "job": job})
    paths = write_report(tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary == json.loads((tmp_path / "summary_zero.json").read_text())
    ref, opt = summary["methods"]["conservative"], summary["methods"]["optimistic"]
    assert ref["time_to_90_s"] == pytest.approx(15.0)
    assert ref["ci95"]["time_to_90_s"] == pytest.approx([10.0, 20.0])
    assert opt["time_to_90_s"] == pytest.approx(21.0)  # (12 + 30) / 2
    assert opt["not_reaching_90"] == 1 and opt["not_reaching_80"] == 1
    assert opt["not_reaching_50"] == 0
    paired = opt["vs_reference"]
    assert paired["method"] == "conservative" and paired["pairs"] == 2
    assert paired["time_to_90_s"]["difference"] == pytest.approx(6.0)  # (2 + 10) / 2
    assert paired["time_to_90_s"]["ci95"] == pytest.approx([2.0, 10.0])
    assert paired["stops"]["difference"] == pytest.approx(1.0)
    assert paired["stops"]["ci95"] == pytest.approx([1.0, 1.0])
    assert paired["time_to_90_s"]["ratio"] == pytest.approx(42 / 30)
    for key in ("time_to_80_s", "time_to_90_s", "stops", "stop_time_s", "pauses"):
        assert key in opt
    assert ref["planning_ms_median"] == pytest.approx(12.0)
    assert ref["coverage_at_30s"] == pytest.approx(0.9)  # past the trace: its last value
    names = {p.name for p in paths}
    assert {"report.md", "coverage_zero.png", "events_zero.png"} <= names
    assert "time_to_90_by_house_zero.png" in names
    report = (tmp_path / "report.md").read_text()
    assert "| time_to_90_s | 15 [10, 20] | 21 [12, 30] |" in report


def test_ratios_where_some_method_reached_90_leave_out_pairs_no_method_finished(tmp_path):
    data = {**TINY, "time_limit_s": 30.0, "seeds": 3}
    data["methods"] = [{"name": "conservative"}, {"name": "optimistic"}]
    config = SweepConfig.from_dict(data)
    results = prepare_folder(config, tmp_path)
    times = {"conservative": (10.0, 20.0, None), "optimistic": (5.0, 10.0, None)}
    for name, per_seed in times.items():
        for seed, t90 in enumerate(per_seed):
            job = next(j for j in config.jobs() if (j["name"], j["seed"]) == (name, seed))
            append_row(results, {**_fake_row(name, seed, t90, 1), "job": job})
    paths = write_report(tmp_path)
    paired = json.loads((tmp_path / "summary.json").read_text())["methods"]["optimistic"]
    paired = paired["vs_reference"]
    assert paired["time_to_90_s"]["ratio"] == pytest.approx(45 / 60)  # (5+10+30)/(10+20+30)
    where = paired["time_to_90_s_where_reached"]
    assert where["pairs"] == 2 and where["ratio"] == pytest.approx(15 / 30)
    assert "speed_safety_zero.png" in {p.name for p in paths}
    assert "where some method reached 90 %" in (tmp_path / "report.md").read_text()


def test_report_of_an_empty_folder_is_a_clear_error(tmp_path):
    with pytest.raises(SweepConfigError, match="not a sweep folder"):
        write_report(tmp_path)
    prepare_folder(SweepConfig.from_dict(TINY), tmp_path)
    with pytest.raises(ValueError, match="no finished episodes"):
        write_report(tmp_path)


# ---------------------------------------------------------------------- video
@pytest.mark.parametrize("ffmpeg", ["auto", None])
def test_video_writer_frame_count(tmp_path, ffmpeg):
    from scenesense_explore.runners.video import VideoWriter, read_video

    writer = VideoWriter(tmp_path / "clip.mp4", fps=5, ffmpeg=ffmpeg)
    rng = np.random.default_rng(0)
    for i in range(7):
        frame = np.full((41, 57, 3), 30 * i, np.uint8)
        frame[:, :10] = rng.integers(0, 255, (41, 10, 3))
        writer.write(frame)
    path = writer.close()
    if ffmpeg is None:
        assert path.suffix == ".gif"
    elif writer.ffmpeg is None:
        pytest.skip("no ffmpeg: the GIF fallback is tested")
    frames = read_video(path)
    assert frames.shape == (7, 42, 58, 3)  # padded to even sizes for the encoder
    assert abs(int(frames[3, 20, 30, 0]) - 90) <= 6  # the content survives encoding


def test_video_rejects_bad_frames(tmp_path):
    from scenesense_explore.runners.video import VideoWriter

    writer = VideoWriter(tmp_path / "clip.mp4", ffmpeg=None)
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        writer.write(np.zeros((4, 4)))
    with pytest.raises(ValueError, match="no frames"):
        writer.close()


@pytest.mark.slow
def test_explore_and_compare_videos_from_the_cli(tmp_path):
    from scenesense_explore.cli import main
    from scenesense_explore.runners.video import find_video, read_video

    for method in ("conservative", "optimistic"):
        args = ["explore", "--house", "9", "--method", method, "--latency", "zero"]
        args += ["--time-limit", "6", "--video", "--quiet", "--out", str(tmp_path / method)]
        assert main(args) == 0
    metrics = json.loads((tmp_path / "conservative" / "metrics.json").read_text())
    frames = read_video(find_video(tmp_path / "conservative"))
    # a frame every 0.5 simulated seconds from the first control step to the end
    assert len(frames) == int(np.floor(metrics["sim_time_s"] / 0.5 + 1e-6)) + 1
    assert frames.shape[1] > 100 and frames.shape[2] > 100
    out = tmp_path / "cmp"
    runs = [str(tmp_path / "conservative"), str(tmp_path / "optimistic")]
    assert main(["compare", *runs, "--video", "--out", str(out)]) == 0
    both = read_video(next(p for p in out.glob("compare.*") if p.suffix in (".mp4", ".gif")))
    assert len(both) == len(frames) and both.shape[2] > 2 * frames.shape[2]
    assert (out / "compare.png").exists()
    other = tmp_path / "other"
    main(["explore", "--house", "19", "--time-limit", "1", "--quiet", "--out", str(other)])
    assert main(["compare", runs[0], str(other), "--out", str(out)]) == 2


def test_an_unfinished_sweep_reports_only_conditions_with_episodes(tmp_path):
    data = {**TINY, "time_limit_s": 30.0}
    data["latency"] = [{"name": "zero", "kind": "zero"}, {"name": "later", "kind": "zero"}]
    data["methods"] = [{"name": "conservative"}, {"name": "optimistic"}]
    config = SweepConfig.from_dict(data)
    results = prepare_folder(config, tmp_path)
    for job in (j for j in config.jobs() if j["latency_model"] == "zero"):
        append_row(results, {**_fake_row(job["name"], job["seed"], 10.0, 1), "job": job})
    names = {p.name for p in write_report(tmp_path)}
    assert "summary_zero.json" in names and "summary_later.json" not in names
    assert not any("later" in name for name in names)
    report = (tmp_path / "report.md").read_text()
    assert "## Conditions without finished episodes" in report and "`later`" in report
