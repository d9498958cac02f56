"""The command line refuses bad values before anything runs: exit code 2 and one line that
names the option, what it allows and what it got."""

from __future__ import annotations

import argparse

import pytest

from scenesense_explore.cli import (
    SUBCOMMAND_PARSERS,
    build_parser,
    house_spec,
    main,
    non_negative_int,
    positive_float,
)


def _refused(capsys, argv: list[str]) -> str:
    """The error line of a refused command line (after asserting exit code 2)."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err, "no error message"
    return err[-1]


@pytest.mark.parametrize("value", ["-5", "0", "nan", "inf", "abc"])
def test_a_bad_time_limit_is_an_argparse_error(capsys, value):
    line = _refused(capsys, ["explore", "--out", "x", "--time-limit", value])
    assert "argument --time-limit: must be a finite number > 0" in line
    assert repr(value) in line


def test_a_negative_house_seed_says_what_a_house_is(capsys):
    line = _refused(capsys, ["explore", "--out", "x", "--house", "-3"])
    assert "house seed must be >= 0, got -3" in line
    for suffix in (".glb", ".gltf", ".obj", ".ply", ".png", ".npy", ".json"):
        assert suffix in line
    assert "unknown format" not in line


def test_house_specs_are_seeds_or_house_files():
    assert house_spec("9") == 9
    assert house_spec("plan.PNG") == "plan.PNG"
    assert house_spec("scans/flat.glb") == "scans/flat.glb"
    for bad in ("-1", "3.5", "notes.txt", "house"):
        with pytest.raises(argparse.ArgumentTypeError):
            house_spec(bad)
    explore = build_parser().parse_args(["explore", "--out", "x"])
    assert explore.house == 9  # the default goes through the same type


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["house", "--out", "x", "--seed", "-1"], "--seed: must be an integer >= 0"),
        (["house", "--out", "x", "--unit-scale", "0"], "--unit-scale: must be a finite number > 0"),
        (["house", "--out", "x", "--pixel-size", "-0.1"], "--pixel-size: pixel_size_m must be > 0"),
        (["house", "--out", "x", "--wall-height", "0.5"], "--wall-height: wall_height_m must"),
        (["house", "--out", "x", "--occupied-below", "0"], "--occupied-below: occupied_below"),
        (["explore", "--out", "x", "--seed", "-2"], "--seed: must be an integer >= 0"),
        (["explore", "--out", "x", "--iterations", "0"], "--iterations: must be an integer >= 1"),
        (["explore", "--out", "x", "--resolution", "2.5"], "--resolution: must be an integer >= 1"),
        (["explore", "--out", "x", "--latency-s", "-0.1"], "--latency-s: must be a finite"),
        (["explore", "--out", "x", "--replan-period", "0"], "--replan-period: must be"),
        (["explore", "--out", "x", "--switch-margin", "-1"], "--switch-margin: must be"),
        (["explore", "--out", "x", "--soft-weight", "-1"], "--soft-weight: must be"),
        (["explore", "--out", "x", "--coverage-target", "1.5"], "--coverage-target: must be a"),
        (["explore", "--out", "x", "--video-period", "0"], "--video-period: must be"),
        (["explore", "--out", "x", "--start", "1", "nan", "0"], "--start: must be a finite number"),
        (["datagen", "--out", "x", "--houses", "0"], "--houses: must be an integer >= 1"),
        (["datagen", "--out", "x", "--first-seed", "-1"], "--first-seed: must be an integer >= 0"),
        (["datagen", "--out", "x", "--episode-time", "-1"], "--episode-time: must be"),
        (["datagen", "--out", "x", "--record-every", "0"], "--record-every: must be"),
        (["datagen", "--out", "x", "--house", "notes.txt"], "--house: must be a path to a .glb"),
        (["train", "--data", "d", "--out", "x", "--steps", "0"], "--steps: must be an integer >="),
        (["train", "--data", "d", "--out", "x", "--batch-size", "-4"], "--batch-size: must be"),
        (["train", "--data", "d", "--out", "x", "--lr", "0"], "--lr: must be a finite number > 0"),
        (["train", "--data", "d", "--out", "x", "--warmup", "-1"], "--warmup: must be an integer"),
        (["train", "--data", "d", "--out", "x", "--checkpoint-every", "0"], "--checkpoint-every"),
        (["train", "--data", "d", "--out", "x", "--known-weight", "2"], "--known-weight: must be"),
        (["train", "--data", "d", "--out", "x", "--band-weight", "0"], "--band-weight: must be"),
        (["calibrate", "--checkpoint", "c", "--data", "d", "--k", "0"], "--k: must be an integer"),
        (["calibrate", "--checkpoint", "c", "--data", "d", "--steps", "-1"], "--steps: must be"),
        (["predict-eval", "--max-samples", "0"], "--max-samples: must be an integer >= 1"),
        (["predict-eval", "--threshold", "1.5"], "--threshold: must be a number in [0, 1]"),
        (["predict-eval", "--seed", "-1"], "--seed: must be an integer >= 0"),
        (["predict-ablation", "--max-samples", "0"], "--max-samples: must be an integer >= 1"),
        (["sweep", "c.toml", "--workers", "0"], "--workers: must be an integer >= 1"),
        (["sweep", "c.toml", "--measured-workers", "-1"], "--measured-workers: must be"),
    ],
)
def test_every_numeric_option_refuses_bad_values(capsys, argv, message):
    assert message in _refused(capsys, argv)


def test_every_numeric_option_has_a_checking_type():
    """No option parses with a bare int or float, which would take negatives, NaN or inf."""
    sub = build_parser()._subparsers._group_actions[0]
    bare = [
        f"{name} {'/'.join(action.option_strings)}"
        for name, parser in sub.choices.items()
        for action in parser._actions
        if action.type in (int, float)
    ]
    assert bare == []


def test_good_values_still_parse():
    args = build_parser().parse_args(
        ["explore", "--out", "x", "--time-limit", "1.5", "--seed", "0", "--start", "-1", "2", "-3"]
    )
    assert args.time_limit == 1.5 and args.seed == 0 and args.start == [-1.0, 2.0, -3.0]
    assert positive_float("1e-4") == 1e-4 and non_negative_int("0") == 0


def test_every_subcommand_has_its_own_parser_function():
    sub = build_parser()._subparsers._group_actions[0]
    assert len(SUBCOMMAND_PARSERS) == len(sub.choices)
    for name, parser in sub.choices.items():
        assert parser.get_default("func").__name__ == "cmd_" + name.replace("-", "_")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"time_limit_s": -5.0}, "time_limit_s must be > 0"),
        ({"time_limit_s": float("nan")}, "time_limit_s must be > 0"),
        ({"coverage_target": 0.0}, r"coverage_target must be in \(0, 1\]"),
        ({"coverage_target": 1.5}, r"coverage_target must be in \(0, 1\]"),
        ({"seeds": [0, -1]}, "episode seeds must be >= 0"),
        ({"houses": {"seeds": [-3]}}, "house seeds must be >= 0"),
    ],
)
def test_the_sweep_config_refuses_the_same_bad_values(change, message):
    """What the command line refuses, a sweep config given to the Python API refuses too."""
    from scenesense_explore.runners.sweep import SweepConfig, SweepConfigError

    tiny = {
        "time_limit_s": 4.0,
        "houses": {"seeds": [9]},
        "latency": [{"name": "zero", "kind": "zero"}],
        "methods": [{"name": "conservative"}],
    }
    with pytest.raises(SweepConfigError, match=message):
        SweepConfig.from_dict({**tiny, **change})
