"""The ``scenesense-explore`` command: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def _house_from_args(args: argparse.Namespace):
    from scenesense_explore.houses import generate_house, house_from_mesh

    if args.mesh:
        return house_from_mesh(
            args.mesh, up_axis=args.up_axis, unit_scale=args.unit_scale,
            allow_non_manifold=args.allow_non_manifold,
        )  # fmt: skip
    return generate_house(args.seed)


def cmd_house(args: argparse.Namespace) -> int:
    """Write a house's mesh, ground truth and top-down picture."""
    from scenesense_explore.houses import export_mesh, split_of
    from scenesense_explore.houses.render import save_house_picture

    t0 = time.perf_counter()
    house = _house_from_args(args)
    build_s = time.perf_counter() - t0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mesh_path = export_mesh(house.mesh, out / f"house.{args.format}")
    gt_path = out / "ground_truth.npz"
    house.ground_truth.save(gt_path)
    picture = save_house_picture(house, out / "house.png")
    gt = house.ground_truth
    summary = {
        "name": house.name,
        "seed": house.seed,
        "split": split_of(house.seed) if house.seed is not None else None,
        "floor_area_m2": round(house.floor_area, 2),
        "rooms": [{"name": r.name, "kind": r.kind, "rect": r.rect} for r in house.rooms],
        "start_pose": [float(v) for v in house.start_pose],
        "grid_shape": list(gt.shape),
        "grid_origin_m": [float(v) for v in gt.origin],
        "voxel_size_m": gt.voxel_size,
        "occupied_voxels": int(gt.occupancy.sum()),
        "build_seconds": round(build_s, 3),
        "files": {"mesh": str(mesh_path), "ground_truth": str(gt_path), "picture": str(picture)},
    }
    (out / "house.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job: build the default test house and picture it."""
    from scenesense_explore.houses import seeds_for

    ns = argparse.Namespace(
        seed=seeds_for("test", 1)[0], mesh=None, out=args.out, format="ply",
        up_axis="auto", unit_scale=1.0, allow_non_manifold=False,
    )  # fmt: skip
    return cmd_house(ns)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="scenesense-explore",
        description="Measure whether predicting unseen 3D occupancy makes exploration "
        "faster and safer.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("house", help="generate (or load) a house; write mesh, ground truth, PNG")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--seed", type=int, default=0, help="procedural house seed (default 0)")
    src.add_argument("--mesh", type=Path, help="a .glb/.gltf/.obj/.ply house mesh instead")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--format", choices=["ply", "glb", "obj"], default="ply", help="mesh format")
    p.add_argument("--up-axis", choices=["auto", "x", "y", "z"], default="auto",
                   help="up axis of --mesh (auto: y for glTF, z otherwise)")  # fmt: skip
    p.add_argument("--unit-scale", type=float, default=1.0, help="--mesh units to metres")
    p.add_argument("--allow-non-manifold", action="store_true", help="accept non-manifold meshes")
    p.set_defaults(func=cmd_house)

    p = sub.add_parser("demo", help="run the main job on the default test house")
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="output folder")
    p.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from scenesense_explore.houses import HouseLoadError

    try:
        return int(args.func(args) or 0)
    except HouseLoadError as exc:
        print(f"scenesense-explore: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
