"""Regimes: robot and sensor presets from the CLI and as sweep axes, in every job and report."""

import json
from pathlib import Path

import pytest

from scenesense_explore.cli import _episode_config, build_parser, main
from scenesense_explore.robots import ROBOT_PRESETS
from scenesense_explore.runners.sweep import (
    SweepConfig,
    SweepConfigError,
    episode_config,
    job_condition,
    job_key,
    run_sweep,
)
from scenesense_explore.runners.sweep_report import write_report
from scenesense_explore.sensors import CAMERA_PRESETS

BASE = {
    "time_limit_s": 3.0,
    "houses": {"seeds": [9]},
    "latency": [{"name": "zero", "kind": "zero"}],
    "methods": [{"name": "optimistic"}],
}
REGIMES = {
    **BASE,
    "robot": [
        {"name": "default"},
        {"name": "fast", "preset": "cmu-fast", "cruise_speed": 1.8},
    ],
    "sensor": [
        {"name": "ideal", "preset": "ideal", "width": 64, "height": 64},
        {"name": "d435", "preset": "d435", "width": 64},
    ],
}


def test_robot_and_sensor_axes_multiply_the_jobs_and_name_every_condition():
    config = SweepConfig.from_dict(REGIMES)
    jobs = config.jobs()
    assert len(jobs) == 4 and len({job_key(j) for j in jobs}) == 4
    assert config.conditions() == ["default_ideal_zero", "default_d435_zero"] + [
        "fast_ideal_zero",
        "fast_d435_zero",
    ]
    fast_d435 = next(j for j in jobs if job_condition(j) == "fast_d435_zero")
    episode = episode_config(fast_d435)
    assert episode.robot.cruise_speed == 1.8 and episode.robot.max_speed == 2.5
    assert episode.follower.cruise_speed == 1.8, "the follower drives the job's robot"
    assert episode.camera.width == 64 and episode.camera.min_range > 0
    assert episode.camera.hfov_deg == CAMERA_PRESETS["d435"].hfov_deg


def test_a_sweep_without_regime_axes_keeps_its_job_keys():
    (job,) = SweepConfig.from_dict(BASE).jobs()
    assert "robot" not in job and "sensor" not in job and job_condition(job) == "zero"
    episode = episode_config(job)
    assert episode.robot is ROBOT_PRESETS["default"] and episode.camera.width == 128
    experiments = Path(__file__).parents[1] / "experiments"
    recorded = json.loads((experiments / "results/headline_rh_v6_frozen/sweep.json").read_text())
    assert SweepConfig.from_toml(experiments / "headline_rh.toml").to_dict() == recorded


@pytest.mark.parametrize(
    ("axis", "entry", "message"),
    [
        ("robot", {"name": "x", "preset": "rocket"}, "unknown robot preset 'rocket'; known"),
        ("robot", {"name": "x", "cruise_speed": -1.0}, "cruise_speed must be a finite number"),
        ("robot", {"preset": "default"}, "needs a name"),
        ("sensor", {"name": "x", "preset": "eye"}, "unknown camera preset 'eye'"),
        ("sensor", {"name": "x", "preset": "d435", "max_range": 0.1}, "minimum range"),
        ("sensor", {"name": "x", "hfov_deg": 200.0}, "1..170"),
    ],
)
def test_bad_regimes_are_clear_errors(axis, entry, message):
    with pytest.raises(SweepConfigError, match=message):
        SweepConfig.from_dict({**BASE, axis: [entry]})


def test_the_cli_takes_presets_and_custom_values_and_refuses_bad_ones(capsys):
    parser = build_parser()
    args = parser.parse_args(
        ["explore", "--out", "x", "--robot", "racecar", "--robot-set", "cruise_speed=3.0"]
        + ["--sensor", "short", "--sensor-set", "max_range=3.0", "--resolution", "96"]
    )
    episode = _episode_config(args)
    assert episode.robot.cruise_speed == 3.0 and episode.robot.max_speed == 4.0
    assert episode.camera.max_range == 3.0 and episode.camera.width == 96
    plain = _episode_config(parser.parse_args(["explore", "--out", "x"]))
    assert plain.camera.width == plain.camera.height == 128 and plain.robot.name == "default"
    assert main(["explore", "--out", "x", "--robot-set", "top_speed=3"]) == 2
    assert "unknown robot fields ['top_speed']" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parser.parse_args(["explore", "--out", "x", "--robot-set", "cruise_speed"])
    with pytest.raises(SystemExit):
        parser.parse_args(["datagen", "--out", "x", "--sensor", "eye"])


@pytest.mark.slow
def test_a_regime_sweep_reports_every_condition(tmp_path):
    data = {**REGIMES, "sensor": REGIMES["sensor"][:1]}
    config = SweepConfig.from_dict(data)
    outcome = run_sweep(config, tmp_path, workers=2, progress=False)
    assert outcome.failed == 0 and len(outcome.rows) == 2
    fast = next(r for r in outcome.rows if r["job"]["robot"]["name"] == "fast")
    assert fast["metrics"]["collisions"] >= 0
    paths = {p.name for p in write_report(tmp_path)}
    assert {"summary_default_ideal_zero.json", "summary_fast_ideal_zero.json"} <= paths
    summary = json.loads((tmp_path / "summary_fast_ideal_zero.json").read_text())
    assert summary["robot"] == "fast" and summary["sensor"] == "ideal"
    report = (tmp_path / "report.md").read_text()
    assert "## Robot `fast`, sensor `ideal`, latency model `zero`" in report


def test_the_cli_sets_what_a_method_trusts_for_stopping(capsys):
    parser = build_parser()
    argv = ["explore", "--out", "x", "--method", "scenesense-vote", "--stop-trust", "predicted"]
    episode = _episode_config(parser.parse_args([*argv, "--stop-free-below", "0.25"]))
    assert episode.trusted_for_stopping == "predicted" and episode.stop_free_below == 0.25
    plain = _episode_config(parser.parse_args(["explore", "--out", "x", "--method", "optimistic"]))
    assert plain.trusted_for_stopping is None
    no_layer = ["explore", "--out", "x", "--method", "optimistic", "--stop-trust", "predicted"]
    assert main(no_layer) == 2
    assert "needs a method with a predicted layer" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        parser.parse_args([*argv, "--stop-free-below", "1.5"])
