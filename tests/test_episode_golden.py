"""Episode metrics stay byte-identical: a few short episodes of each loop, under zero and
fixed latency, against ``metrics.json`` texts recorded from the runner.

The recorded texts guard refactors of the runner, the follower and the planners: a change
that means to alter behaviour regenerates them (``python tests/test_episode_golden.py
--write``) and says so in its commit. Bit-identical reruns need a fresh process per episode
(OMPL's random stream is seeded once per process), and the same CPU kind (numpy's and
Open3D's vector kernels differ in the last bits between instruction sets), so the check runs
where the CPU matches the recorded one and is skipped with its reason elsewhere.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import platform
import sys
import tempfile
from pathlib import Path

import pytest

GOLDEN = Path(__file__).parent / "data" / "golden_metrics.json"

# (name, method, loop, latency kind, fixed seconds, house, seed)
EPISODES = (
    ("conservative-sp-zero", "conservative", "stop_and_plan", "zero", 0.0, 9, 0),
    ("optimistic-sp-fixed", "optimistic", "stop_and_plan", "fixed", 0.1, 19, 1),
    ("optimistic-rh-zero", "optimistic", "receding_horizon", "zero", 0.0, 9, 2),
    ("conservative-rh-fixed", "conservative", "receding_horizon", "fixed", 0.1, 29, 0),
    ("heuristic-rh-fixed", "heuristic", "receding_horizon", "fixed", 0.1, 9, 0),
    ("oracle-sp-fixed", "oracle", "stop_and_plan", "fixed", 0.1, 19, 0),
)
TIME_LIMIT_S = 15.0


def cpu_kind() -> str:
    """The CPU's model name and the vector extensions that change floating-point results."""
    model, flags = platform.processor(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
    except OSError:
        pass
    wanted = ("avx2", "avx512f", "avx512_bf16", "amx_tile")
    return f"{model} [{' '.join(f for f in wanted if f in flags)}]"


def episode_metrics(spec: tuple) -> str:
    """The ``metrics.json`` text of one episode, exactly as ``explore`` writes it."""
    from scenesense_explore.runners import EpisodeConfig, LatencyModel, LoopConfig, run_episode
    from scenesense_explore.runners.report import write_episode
    from scenesense_explore.sensors import CameraConfig

    _, method, loop, latency, fixed_s, house, seed = spec
    config = EpisodeConfig(
        seed=seed,
        method=method,
        loop=LoopConfig(kind=loop),
        latency=LatencyModel(latency, fixed_s),
        camera=CameraConfig(width=64, height=64),
        time_limit_s=TIME_LIMIT_S,
        prediction={"fixed_latency_s": 0.5} if method == "heuristic" else {},
    )
    result = run_episode(house, config)
    with tempfile.TemporaryDirectory() as out:
        write_episode(result, Path(out))
        return (Path(out) / "metrics.json").read_text()


def run_all() -> dict[str, str]:
    """Every episode in a fresh process of its own (spawned, one task per process)."""
    context = mp.get_context("spawn")
    with context.Pool(2, maxtasksperchild=1) as pool:
        texts = pool.map(episode_metrics, EPISODES, chunksize=1)
    return {spec[0]: text for spec, text in zip(EPISODES, texts, strict=True)}


@pytest.mark.slow
def test_episode_metrics_unchanged():
    recorded = json.loads(GOLDEN.read_text())
    if recorded["cpu"] != cpu_kind():
        pytest.skip(f"recorded on {recorded['cpu']}, this CPU is {cpu_kind()}")
    now = run_all()
    for name, text in now.items():
        assert text == recorded["metrics"][name], f"{name}: metrics.json changed"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="record the texts anew")
    args = parser.parse_args(argv)
    texts = run_all()
    if args.write:
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        GOLDEN.write_text(json.dumps({"cpu": cpu_kind(), "metrics": texts}, indent=1) + "\n")
        print(f"wrote {GOLDEN}")
        return 0
    recorded = json.loads(GOLDEN.read_text())["metrics"]
    changed = [name for name, text in texts.items() if text != recorded.get(name)]
    print("changed: " + (", ".join(changed) if changed else "none"))
    for name in changed:
        before, now = json.loads(recorded.get(name, "{}")), json.loads(texts[name])
        keys = sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))
        print(f"  {name}: {', '.join(keys)}")
    return 1 if changed else 0


if __name__ == "__main__":
    sys.exit(main())
