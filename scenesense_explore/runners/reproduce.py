"""Every published figure from one command: rerun the sweeps and benchmarks a manifest names
(``experiments/published.toml``) into a fresh folder and check them against the committed
results.

What must agree, and how:

* zero- and fixed-latency episodes are pure functions of their job on one kind of CPU: each
  fresh row's metrics must equal the committed row's exactly;
* measured-latency episodes depend on this machine's clock: each method's median paired
  ratio (time to 90 % against its reference method on the same house and seed) must agree
  within the claim's tolerance;
* benchmarks time things against an anchor measured in the same run: their named ratios must
  agree within the tolerance, with both CPUs recorded.

Sweeps resume (a second call reruns nothing that finished), so a long reproduction can be
stopped and started again. ``quick`` runs a few named jobs of each sweep, for CI.
"""

from __future__ import annotations

import json
import math
import shutil
import statistics
import subprocess
import sys
import time
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from scenesense_explore.runners.sweep import (
    RESULTS_FILE,
    SweepConfig,
    SweepConfigError,
    job_condition,
    job_key,
    latest_rows,
    read_rows,
    run_sweep,
)
from scenesense_explore.runners.sweep_report import write_report

DEFAULT_MANIFEST = Path("experiments/published.toml")
EXACT_LATENCIES = ("zero", "fixed")  # latency kinds whose episodes reproduce bit for bit
CHECK_FILE = "check.json"


@dataclass(frozen=True)
class SweepClaim:
    """A committed sweep folder and the config that makes it; ``quick`` names the jobs CI
    reruns (``houses``, ``seeds``, ``methods``: subsets of the config's)."""

    name: str
    config: Path
    results: Path
    quick: Mapping[str, Sequence] = field(default_factory=dict)
    tolerance: float = 0.25  # measured-latency ratios: relative agreement asked for


@dataclass(frozen=True)
class BenchmarkClaim:
    """A benchmark script, its committed figures (a JSON file) and the ratios to compare."""

    name: str
    script: Path
    results: Path
    ratios: tuple[str, ...]
    args: tuple[str, ...] = ()
    tolerance: float = 0.35  # hosts differ; ratios against a same-run anchor far less


@dataclass
class Check:
    """One claim's verdict."""

    name: str
    kind: str  # "sweep" | "benchmark"
    passed: bool
    compared: int = 0  # rows or ratios compared
    differing: list[str] = field(default_factory=list)  # what disagreed, one line each
    missing: list[str] = field(default_factory=list)  # committed jobs with no fresh row
    wall_s: float = 0.0
    details: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Manifest:
    sweeps: tuple[SweepClaim, ...]
    benchmarks: tuple[BenchmarkClaim, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in (*self.sweeps, *self.benchmarks))


def load_manifest(path: str | Path = DEFAULT_MANIFEST) -> Manifest:
    """Read a manifest; its paths are relative to its own folder."""
    path = Path(path)
    if not path.is_file():
        raise SweepConfigError(f"no manifest at {path}")
    data, base = tomllib.loads(path.read_text()), path.parent
    known = {"sweep", "benchmark"}
    if set(data) - known:
        raise SweepConfigError(f"unknown manifest tables {sorted(set(data) - known)}")
    sweeps = tuple(
        SweepClaim(
            name=s["name"],
            config=base / s["config"],
            results=base / s["results"],
            quick=s.get("quick", {}),
            tolerance=s.get("tolerance", SweepClaim.tolerance),
        )
        for s in data.get("sweep", [])
    )
    benchmarks = tuple(
        BenchmarkClaim(
            name=b["name"],
            script=base / b["script"],
            results=base / b["results"],
            ratios=tuple(b["ratios"]),
            args=tuple(b.get("args", ())),
            tolerance=b.get("tolerance", BenchmarkClaim.tolerance),
        )
        for b in data.get("benchmark", [])
    )
    names = [c.name for c in (*sweeps, *benchmarks)]
    if len(set(names)) != len(names):
        raise SweepConfigError("manifest claim names must be unique")
    return Manifest(sweeps, benchmarks)


def quick_config(config: SweepConfig, quick: Mapping[str, Sequence]) -> SweepConfig:
    """The sweep restricted to the quick jobs: the same job settings, fewer jobs."""
    unknown = set(quick) - {"houses", "seeds", "methods"}
    if unknown:
        raise SweepConfigError(f"unknown quick keys {sorted(unknown)}")
    wanted = set(quick.get("methods", [m.name for m in config.methods]))
    methods = tuple(m for m in config.methods if m.name in wanted)
    if len(methods) != len(wanted):
        raise SweepConfigError(f"quick methods {sorted(wanted)} not all in the sweep")
    return replace(
        config,
        houses=tuple(quick.get("houses", config.houses)),
        seeds=tuple(quick.get("seeds", config.seeds)),
        methods=methods,
        reference=config.reference if config.reference in wanted else None,
    )


def compare_sweep(
    config: SweepConfig, committed: Iterable[Mapping], fresh: Iterable[Mapping], tolerance: float
) -> tuple[int, list[str], list[str], dict]:
    """(rows compared, what differs, committed jobs missing from the fresh rows, ratios):
    exact metrics for zero/fixed latency, median paired time-to-90 ratios for measured."""
    fresh_rows = {job_key(r["job"]): r for r in fresh}
    jobs = {job_key(j) for j in config.jobs()}
    committed_rows = [r for r in committed if job_key(r["job"]) in jobs]
    compared, differing, missing = 0, [], []
    measured: dict[str, list[tuple[Mapping, Mapping]]] = {}
    for row in committed_rows:
        key = job_key(row["job"])
        if key not in fresh_rows:
            missing.append(_describe(row["job"]))
            continue
        new = fresh_rows[key]
        if row["job"]["latency"]["kind"] in EXACT_LATENCIES:
            compared += 1
            changed = _changed_fields(row.get("metrics"), new.get("metrics"))
            if changed:
                differing.append(f"{_describe(row['job'])}: {', '.join(changed[:6])}")
        else:
            measured.setdefault(job_condition(row["job"]), []).append((row, new))
    ratios = {}
    for model, pairs in measured.items():
        for method, (before, now) in _measured_ratios(config, pairs).items():
            compared += 1
            ratios[f"{model}/{method}"] = {"committed": before, "fresh": now}
            if before is None or now is None:
                continue
            if abs(math.log(now / before)) > math.log1p(tolerance):
                differing.append(
                    f"{model}/{method}: time to 90 % {now:.3f}x its reference, "
                    f"committed {before:.3f}x (tolerance {tolerance:.0%})"
                )
    return compared, differing, missing, ratios


def _changed_fields(a: Mapping | None, b: Mapping | None) -> list[str]:
    """The figures both rows have that differ (a figure the code added after the committed
    row was made has nothing to be compared with)."""
    if a is None or b is None:
        return [] if a == b else ["metrics (an episode failed)"]
    a, b = json.loads(json.dumps(a)), json.loads(json.dumps(b))  # as written to disk
    return sorted(k for k in set(a) & set(b) if a[k] != b[k])


def _describe(job: Mapping) -> str:
    return f"{job.get('name', job['method'])} house {job['house']} seed {job['seed']}"


def _measured_ratios(
    config: SweepConfig, pairs: list[tuple[Mapping, Mapping]]
) -> dict[str, tuple[float | None, float | None]]:
    """Per method: (committed, fresh) median over houses and seeds of its time to 90 %
    against its reference method's on the same house and seed."""
    out = {}
    for side in (0, 1):
        rows = [pair[side] for pair in pairs]
        by = {(r["job"]["house"], r["job"]["seed"], r["job"]["name"]): r for r in rows}
        for (house, seed, name), row in by.items():
            reference = config.reference_of(name)
            ref = by.get((house, seed, reference))
            if reference == name or ref is None:
                continue
            a, b = _t90(row), _t90(ref)
            if a is not None and b is not None and b > 0:
                out.setdefault(name, ([], []))[side].append(a / b)
    return {name: (_median_or_none(c), _median_or_none(f)) for name, (c, f) in out.items()}


def _median_or_none(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


def _t90(row: Mapping) -> float | None:
    return (row.get("metrics") or {}).get("time_to_90_s")


def reproduce_sweep(
    claim: SweepClaim, out: Path, quick: bool, workers: int, progress: bool
) -> Check:
    """Run the claim's sweep (or its quick jobs) into ``out`` and compare with the
    committed rows."""
    t0 = time.perf_counter()
    config = SweepConfig.from_toml(claim.config)
    if quick:
        config = quick_config(config, claim.quick)
    outcome = run_sweep(config, out, workers=workers, progress=progress)
    if not quick:
        write_report(out)
    committed = latest_rows(read_rows(claim.results / RESULTS_FILE)).values()
    compared, differing, missing, ratios = compare_sweep(
        config, committed, outcome.rows, claim.tolerance
    )
    failed = [f"{_describe(r['job'])}: {r['error']}" for r in outcome.rows if r.get("error")]
    return Check(
        claim.name,
        "sweep",
        passed=not differing and not missing and not failed and compared > 0,
        compared=compared,
        differing=failed + differing,
        missing=missing,
        wall_s=time.perf_counter() - t0,
        details={"ran": outcome.ran, "jobs": len(outcome.rows), "measured_ratios": ratios},
    )


def run_benchmark(claim: BenchmarkClaim, out: Path) -> dict:
    """Run a benchmark script; its figures (the last JSON line it prints), this CPU, the
    command and the commit, written to ``out``."""
    from scenesense_explore.predictor.hardware import cpu_facts
    from scenesense_explore.runners.sweep import code_version

    command = [sys.executable, str(claim.script), *claim.args]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{claim.script} failed ({done.returncode}): {done.stderr[-2000:]}")
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if not lines:
        raise RuntimeError(f"{claim.script} printed no JSON line")
    record = {
        "figures": json.loads(lines[-1]),
        "cpu": cpu_facts().to_dict(),
        "command": " ".join(["python", str(claim.script), *claim.args]),
        "code_version": code_version(),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2) + "\n")
    return record


def compare_benchmark(claim: BenchmarkClaim, committed: Mapping, fresh: Mapping) -> Check:
    compared, differing, ratios = 0, [], {}
    for name in claim.ratios:
        before, now = committed["figures"].get(name), fresh["figures"].get(name)
        compared += 1
        ratios[name] = {"committed": before, "fresh": now}
        if not isinstance(before, (int, float)) or not isinstance(now, (int, float)):
            differing.append(f"{name}: committed {before!r}, fresh {now!r}")
        elif before <= 0 or now <= 0 or abs(math.log(now / before)) > math.log1p(claim.tolerance):
            differing.append(
                f"{name}: {now} against committed {before} (tolerance {claim.tolerance:.0%})"
            )
    cpus = {"committed": committed.get("cpu", {}).get("model"), "fresh": fresh["cpu"]["model"]}
    return Check(
        claim.name,
        "benchmark",
        passed=not differing,
        compared=compared,
        differing=differing,
        details={"ratios": ratios, "cpu": cpus},
    )


def reproduce_benchmark(claim: BenchmarkClaim, out: Path) -> Check:
    t0 = time.perf_counter()
    fresh = run_benchmark(claim, out)
    if not claim.results.is_file():
        check = Check(claim.name, "benchmark", False, missing=[f"no {claim.results}"])
    else:
        check = compare_benchmark(claim, json.loads(claim.results.read_text()), fresh)
    check.wall_s = time.perf_counter() - t0
    return check


def reproduce(
    manifest: Manifest,
    out: str | Path,
    quick: bool = False,
    only: Sequence[str] = (),
    workers: int = 2,
    benchmarks: bool = True,
    progress: bool = True,
) -> list[Check]:
    """Rerun the manifest's claims (``only``: these names) into ``out`` and check them;
    writes ``out/check.json``. Quick runs skip the benchmarks (timings need a quiet host)."""
    out = Path(out)
    unknown = set(only) - set(manifest.names)
    if unknown:
        raise SweepConfigError(
            f"unknown claims {sorted(unknown)}; the manifest has {list(manifest.names)}"
        )
    wanted = set(only) or set(manifest.names)
    checks = []
    for claim in manifest.sweeps:
        if claim.name in wanted:
            folder = out / "quick" / claim.name if quick else out / claim.name
            checks.append(reproduce_sweep(claim, folder, quick, workers, progress))
    if benchmarks and not quick:
        for bench in manifest.benchmarks:
            if bench.name in wanted:
                checks.append(reproduce_benchmark(bench, out / "benchmarks" / f"{bench.name}.json"))
    out.mkdir(parents=True, exist_ok=True)
    (out / CHECK_FILE).write_text(json.dumps([asdict(c) for c in checks], indent=2) + "\n")
    return checks


def publish(manifest: Manifest, out: str | Path, only: Sequence[str] = ()) -> list[Path]:
    """Copy a finished reproduction over the committed results (sweep folders whole,
    benchmark figures), so that each committed folder holds the rows of one run."""
    out, written = Path(out), []
    wanted = set(only) or set(manifest.names)
    for claim in manifest.sweeps:
        source = out / claim.name
        if claim.name in wanted and (source / RESULTS_FILE).is_file():
            keep = claim.results / "README.md"
            readme = keep.read_text() if keep.is_file() else None
            shutil.rmtree(claim.results, ignore_errors=True)
            shutil.copytree(source, claim.results)
            if readme is not None:
                keep.write_text(readme)
            written.append(claim.results)
    for bench in manifest.benchmarks:
        source = out / "benchmarks" / f"{bench.name}.json"
        if bench.name in wanted and source.is_file():
            bench.results.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, bench.results)
            written.append(bench.results)
    return written


def format_checks(checks: Sequence[Check]) -> str:
    """A table of the verdicts, then what disagreed."""
    lines = ["| claim | kind | verdict | compared | wall |", "|---|---|---|---|---|"]
    for c in checks:
        verdict = "agrees" if c.passed else "DIFFERS"
        lines.append(f"| {c.name} | {c.kind} | {verdict} | {c.compared} | {c.wall_s:.0f} s |")
    for c in checks:
        for line in [*c.differing[:10], *(f"missing: {m}" for m in c.missing[:10])]:
            lines.append(f"- {c.name}: {line}")
    return "\n".join(lines)
