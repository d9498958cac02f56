"""A manifest of datagen folders: per shard its SHA-256, frames and driving policy, so a model's
data can be checked without committing it.

    python experiments/data_manifest.py runs/data/train_varied runs/data/val \\
        --out experiments/results/predictor_v2/data_manifest.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np


def shard_record(path: Path) -> dict:
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    with np.load(path, allow_pickle=False) as shard:
        frames = len(shard["gt"])
        policy = str(shard["policy"]) if "policy" in shard.files else None
    return {"shard": path.name, "sha256": digest, "frames": frames, "policy": policy}


def folder_record(folder: Path) -> dict:
    shards = [shard_record(p) for p in sorted(folder.glob("*.npz"))]
    index = folder / "index.json"
    runs = json.loads(index.read_text()).get("runs", []) if index.is_file() else []
    policies: dict[str, int] = {}
    for s in shards:
        policies[str(s["policy"])] = policies.get(str(s["policy"]), 0) + s["frames"]
    return {
        "folder": str(folder),
        "shards": len(shards),
        "frames": sum(s["frames"] for s in shards),
        "frames_per_policy": policies,
        "configs": [r.get("config") for r in runs],
        "files": shards,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    manifest = {f.name: folder_record(f) for f in args.folders}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(manifest, indent=1))
    for name, rec in manifest.items():
        print(f"{name}: {rec['shards']} shards, {rec['frames']} frames {rec['frames_per_policy']}")


if __name__ == "__main__":
    main()
