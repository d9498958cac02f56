"""Loading real house meshes (.glb/.gltf/.obj/.ply) and exporting procedural ones.

Loaded meshes get the same ground truth as procedural houses: they are converted to z-up
metres, shifted so the floor surface is at z = 0, and voxelised with ``voxelize_mesh``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
from scipy import ndimage

from scenesense_explore.houses.geometry import TriangleMesh
from scenesense_explore.houses.groundtruth import GroundTruth, voxelize_mesh
from scenesense_explore.houses.house import House

MESH_FORMATS = (".glb", ".gltf", ".obj", ".ply")
UpAxis = Literal["x", "y", "z", "auto"]


class HouseLoadError(ValueError):
    """A mesh file could not be turned into a house; the message names the file and why."""

    def __init__(self, path: str | Path, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path, self.problem = Path(path), problem


_TO_Z_UP = {
    "z": np.eye(3),
    "y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),  # glTF's y-up to z-up
    "x": np.array([[0, 0, 1.0], [0, 1, 0], [-1, 0, 0]]),
}


def _read(path: Path) -> TriangleMesh:
    import trimesh  # lazy: only loading needs it

    try:
        loaded = trimesh.load(path, process=False, force=None)
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise HouseLoadError(path, f"cannot be parsed as {path.suffix} ({exc})") from None
    geoms = list(loaded.dump()) if isinstance(loaded, trimesh.Scene) else [loaded]
    geoms = [g for g in geoms if isinstance(g, trimesh.Trimesh) and len(g.faces)]
    if not geoms:
        raise HouseLoadError(path, "contains no triangles")
    parts = []
    for g in geoms:
        try:
            visual = g.visual.to_color() if g.visual.kind == "texture" else g.visual
            colors = np.asarray(visual.face_colors)[:, :3] / 255.0
        except Exception:  # materials that trimesh cannot bake: fall back to grey
            colors = np.full((len(g.faces), 3), 0.7)
        parts.append(TriangleMesh(np.asarray(g.vertices), np.asarray(g.faces), colors))
    return TriangleMesh.concatenate(parts)


def _validate(mesh: TriangleMesh, path: Path, allow_non_manifold: bool) -> None:
    if not np.isfinite(mesh.vertices).all():
        raise HouseLoadError(path, "has NaN or infinite vertex coordinates")
    if mesh.faces.min() < 0 or mesh.faces.max() >= len(mesh.vertices):
        raise HouseLoadError(path, "has faces that index missing vertices")
    areas = np.linalg.norm(mesh.face_normals(), axis=1)
    if not areas.any():
        raise HouseLoadError(path, "has only degenerate (zero-area) triangles")
    if not allow_non_manifold:
        edges = np.sort(mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        bad = int((counts > 2).sum())
        if bad:
            raise HouseLoadError(
                path,
                f"is non-manifold ({bad} edges shared by more than two triangles); "
                "repair it or pass allow_non_manifold=True",
            )


def _floor_height(mesh: TriangleMesh, path: Path) -> float:
    """Height of the largest upward-facing surface in the lower half of the mesh."""
    tri = mesh.vertices[mesh.faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(cross, axis=1) / 2
    up = cross[:, 2] > 0.9 * np.maximum(2 * area, 1e-12)
    z = tri[:, :, 2].mean(axis=1)
    (x0, y0, z0), (x1, y1, z1) = mesh.bounds
    low = up & (z <= z0 + 0.5 * (z1 - z0))
    if low.any():
        bins = np.floor((z[low] - z0) / 0.05).astype(int)
        per_bin = np.bincount(bins, weights=area[low])
        best = int(np.argmax(per_bin))
        if per_bin[best] >= 0.25 * (x1 - x0) * (y1 - y0):
            sel = np.flatnonzero(low)[bins == best]
            order = np.argsort(z[sel])
            cum = np.cumsum(area[sel][order])
            return float(z[sel][order][np.searchsorted(cum, cum[-1] / 2)])
    raise HouseLoadError(
        path,
        "has no floor (no upward-facing surface covers a quarter of its footprint); "
        "check the up axis (up_axis=...) and the units (unit_scale=...)",
    )


def load_mesh(
    path: str | Path,
    up_axis: UpAxis = "auto",
    unit_scale: float = 1.0,
    allow_non_manifold: bool = False,
) -> TriangleMesh:
    """Read and validate a mesh; return it z-up, in metres, with its floor at z = 0.

    ``up_axis="auto"`` means y for glTF (.glb/.gltf, whose spec is y-up) and z otherwise;
    ``unit_scale`` converts file units to metres (0.001 for millimetres).
    """
    path = Path(path)
    if not path.exists():
        raise HouseLoadError(path, "file not found")
    if path.suffix.lower() not in MESH_FORMATS:
        raise HouseLoadError(path, f"unknown format {path.suffix!r}; use one of {MESH_FORMATS}")
    if path.stat().st_size == 0:
        raise HouseLoadError(path, "is empty")
    if not (np.isfinite(unit_scale) and unit_scale > 0):
        raise HouseLoadError(path, f"unit_scale must be a positive number, got {unit_scale}")
    axis = (
        ("y" if path.suffix.lower() in (".glb", ".gltf") else "z") if up_axis == "auto" else up_axis
    )
    if axis not in _TO_Z_UP:
        raise HouseLoadError(path, f"up_axis must be x, y, z or auto, got {up_axis!r}")
    mesh = _read(path)
    _validate(mesh, path, allow_non_manifold)
    mesh.vertices = mesh.vertices @ _TO_Z_UP[axis].T * unit_scale
    mesh.vertices[:, 2] -= _floor_height(mesh, path)
    return mesh


def house_from_mesh(
    path: str | Path,
    up_axis: UpAxis = "auto",
    unit_scale: float = 1.0,
    voxel_size: float = 0.1,
    robot_radius: float = 0.25,
    robot_height: float = 1.0,
    allow_non_manifold: bool = False,
) -> House:
    """A House from a mesh file: ground truth from the mesh, start pose at the most open
    reachable spot of the largest navigable area."""
    path = Path(path)
    mesh = load_mesh(path, up_axis, unit_scale, allow_non_manifold)
    gt = voxelize_mesh(mesh, voxel_size)
    start = start_in_largest_area(gt, robot_radius, robot_height, path)
    return House(path.stem, mesh, gt, start, rooms=[], source=path)


def start_in_largest_area(
    gt: GroundTruth, robot_radius: float, robot_height: float, path: str | Path
) -> np.ndarray:
    """The start rule for loaded houses: (x, y, yaw 0) at the most open spot (farthest
    from any obstacle) of the largest connected area where the robot fits."""
    nav = gt.navigable(robot_radius, robot_height)
    labels, count = ndimage.label(nav)
    if count == 0:
        raise HouseLoadError(path, f"has no floor area where a {robot_radius} m robot fits")
    biggest = labels == int(np.argmax(np.bincount(labels.ravel())[1:])) + 1
    clearance = ndimage.distance_transform_edt(biggest)
    i, j = np.unravel_index(int(np.argmax(clearance)), clearance.shape)
    return np.array([gt.centers(0)[i], gt.centers(1)[j], 0.0])


def export_mesh(mesh: TriangleMesh, path: str | Path) -> Path:
    """Write a mesh with its face colours; glTF files are written y-up as the spec requires."""
    import trimesh

    path = Path(path)
    if path.suffix.lower() not in MESH_FORMATS:
        raise ValueError(f"{path}: unknown format {path.suffix!r}; use one of {MESH_FORMATS}")
    verts = mesh.vertices
    if path.suffix.lower() in (".glb", ".gltf"):
        verts = verts @ _TO_Z_UP["y"]  # inverse rotation: z-up to y-up
    colors = np.concatenate(
        [np.round(mesh.face_colors * 255), np.full((len(mesh.faces), 1), 255)], axis=1
    ).astype(np.uint8)
    tm = trimesh.Trimesh(verts, mesh.faces, face_colors=colors, process=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    tm.export(path)
    return path
