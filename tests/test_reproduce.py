"""`reproduce`: rerun published sweeps and benchmarks and check them against committed ones."""

import json
import shutil
from pathlib import Path

import pytest
from test_sweep import TINY, write_toml

from scenesense_explore.runners.reproduce import (
    BenchmarkClaim,
    compare_benchmark,
    compare_sweep,
    format_checks,
    load_manifest,
    publish,
    quick_config,
    reproduce,
)
from scenesense_explore.runners.sweep import SweepConfig, SweepConfigError, run_sweep

REPO = Path(__file__).parents[1]


def test_the_published_manifest_names_existing_configs_results_and_quick_jobs():
    manifest = load_manifest(REPO / "experiments" / "published.toml")
    assert manifest.sweeps and manifest.benchmarks
    for claim in manifest.sweeps:
        assert claim.config.is_file() and (claim.results / "episodes.jsonl").is_file()
        quick = quick_config(SweepConfig.from_toml(claim.config), claim.quick)
        assert 0 < len(quick.jobs()) <= 4, "the quick subset stays a few episodes"
    for bench in manifest.benchmarks:
        assert bench.script.is_file() and bench.ratios


def test_manifest_and_quick_subsets_give_clear_errors(tmp_path):
    bad = tmp_path / "m.toml"
    bad.write_text('[[sweeps]]\nname = "x"\n')
    with pytest.raises(SweepConfigError, match="unknown manifest tables"):
        load_manifest(bad)
    with pytest.raises(SweepConfigError, match="no manifest"):
        load_manifest(tmp_path / "missing.toml")
    config = SweepConfig.from_dict(TINY)
    with pytest.raises(SweepConfigError, match="not all in the sweep"):
        quick_config(config, {"methods": ["teleport"]})
    with pytest.raises(SweepConfigError, match="unknown quick keys"):
        quick_config(config, {"house": [9]})
    subset = quick_config(config, {"seeds": [1], "methods": ["conservative"]})
    full = {json.dumps(j, sort_keys=True) for j in config.jobs()}
    assert [json.dumps(j, sort_keys=True) in full for j in subset.jobs()] == [True]


def _row(name, house, seed, t90, kind="measured", **metrics):
    job = {"name": name, "method": name, "house": house, "seed": seed}
    job |= {"latency_model": kind, "latency": {"kind": kind, "fixed_s": 0.1}}
    return {"job": job, "metrics": {"time_to_90_s": t90, **metrics}, "error": None}


def test_measured_rows_compare_as_paired_ratios_and_exact_rows_exactly():
    data = {**TINY, "latency": [{"name": "measured", "kind": "measured"}], "seeds": 1}
    data["methods"] = [{"name": "conservative"}, {"name": "optimistic"}]
    config = SweepConfig.from_dict({**data, "reference": "optimistic"})

    def rows(t_cons, t_opt):
        jobs = {j["name"]: j for j in config.jobs()}
        return [
            {"job": jobs["conservative"], "metrics": {"time_to_90_s": t_cons}},
            {"job": jobs["optimistic"], "metrics": {"time_to_90_s": t_opt}},
        ]

    compared, differing, missing, ratios = compare_sweep(config, rows(60, 40), rows(62, 41), 0.25)
    assert compared == 1 and not differing and not missing
    assert ratios["measured/conservative"]["committed"] == pytest.approx(1.5)
    _, differing, _, _ = compare_sweep(config, rows(60, 40), rows(90, 40), 0.25)
    assert differing and "tolerance 25%" in differing[0]
    _, _, missing, _ = compare_sweep(config, rows(60, 40), rows(60, 40)[:1], 0.25)
    assert missing == ["optimistic house 9 seed 0"]


def test_benchmark_ratios_agree_within_the_tolerance_and_name_the_cpus():
    claim = BenchmarkClaim("b", Path("b.py"), Path("b.json"), ("speedup",), tolerance=0.3)
    committed = {"figures": {"speedup": 10.0}, "cpu": {"model": "A"}}

    def fresh(figures):
        return {"figures": figures, "cpu": {"model": "B"}}

    near = compare_benchmark(claim, committed, fresh({"speedup": 12.0}))
    assert near.passed and near.details["cpu"] == {"committed": "A", "fresh": "B"}
    far = compare_benchmark(claim, committed, fresh({"speedup": 5.0}))
    assert not far.passed and "speedup" in far.differing[0]
    assert not compare_benchmark(claim, committed, fresh({})).passed


@pytest.mark.slow
def test_a_quick_reproduction_agrees_with_its_sweep_and_catches_a_changed_row(tmp_path):
    config_path = write_toml(tmp_path / "tiny.toml", TINY)
    committed = tmp_path / "committed"
    run_sweep(SweepConfig.from_toml(config_path), committed, workers=2, progress=False)
    manifest_path = tmp_path / "published.toml"
    manifest_path.write_text(
        '[[sweep]]\nname = "tiny"\nconfig = "tiny.toml"\nresults = "committed"\n'
        'quick = { seeds = [1], methods = ["optimistic-rh"] }\n'
    )
    manifest = load_manifest(manifest_path)
    (check,) = reproduce(manifest, tmp_path / "fresh", quick=True, progress=False)
    assert check.passed and check.compared == 1, format_checks([check])
    assert json.loads((tmp_path / "fresh" / "check.json").read_text())[0]["passed"]

    rows = [json.loads(line) for line in (committed / "episodes.jsonl").read_text().splitlines()]
    for row in rows:
        row["metrics"]["path_length_m"] += 0.001
    (committed / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (again,) = reproduce(manifest, tmp_path / "fresh", quick=True, progress=False)
    assert again.details["ran"] == 0, "the reproduction resumes: nothing reruns"
    assert not again.passed and "path_length_m" in again.differing[0]
    assert "DIFFERS" in format_checks([again])

    (full,) = reproduce(manifest, tmp_path / "full", progress=False)
    (committed / "README.md").write_text("kept\n")
    publish(manifest, tmp_path / "full")
    assert (committed / "README.md").read_text() == "kept\n"
    (after,) = reproduce(manifest, tmp_path / "full", progress=False)
    assert after.passed and after.compared == 4 and (committed / "report.md").is_file()
    shutil.rmtree(tmp_path / "fresh")


@pytest.mark.slow
def test_the_published_sweeps_reproduce_on_their_quick_jobs(tmp_path):
    """The CI subset of `make results`: a few committed episodes of each published sweep,
    rerun with today's code, agree with the committed rows exactly (zero and fixed latency)."""
    from test_episode_golden import cpu_kind

    manifest = load_manifest(REPO / "experiments" / "published.toml")
    checks = reproduce(manifest, tmp_path, quick=True, progress=False)
    rows = [json.loads(line) for line in (manifest.sweeps[0].results / "episodes.jsonl").open()]
    if any(c.differing for c in checks) and "avx512f" not in cpu_kind():
        pytest.skip(f"committed on an AVX-512 host; this CPU is {cpu_kind()}")
    assert all(c.passed for c in checks), format_checks(checks)
    assert len({r["code_version"]["commit"] for r in rows}) == 1, "rows of one commit"


def test_only_figures_both_rows_have_are_compared():
    from scenesense_explore.runners.reproduce import _changed_fields

    committed = {"time_to_90_s": 40.0, "collisions": 0}
    fresh = {"time_to_90_s": 40.0, "collisions": 0, "coverage_auc": 0.7}
    assert _changed_fields(committed, fresh) == []
    assert _changed_fields(committed, {**fresh, "collisions": 1}) == ["collisions"]
    assert _changed_fields(committed, None) == ["metrics (an episode failed)"]
