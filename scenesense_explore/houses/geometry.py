"""Triangle meshes and axis-aligned boxes: the plain geometry every other room consumes."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Corner order of a unit box; index bits are (x, y, z).
_BOX_CORNERS = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=float)
# Twelve outward-facing triangles (counter-clockwise seen from outside).
_BOX_FACES = np.array(
    [
        [0, 2, 3],
        [0, 3, 1],  # z-
        [4, 5, 7],
        [4, 7, 6],  # z+
        [0, 1, 5],
        [0, 5, 4],  # y-
        [2, 6, 7],
        [2, 7, 3],  # y+
        [0, 4, 6],
        [0, 6, 2],  # x-
        [1, 3, 7],
        [1, 7, 5],  # x+
    ],
    dtype=np.int32,
)


@dataclass
class TriangleMesh:
    """A triangle soup with one RGB colour (0..1) per face; coordinates in metres, z up."""

    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int32
    face_colors: np.ndarray  # (F, 3) float32 in [0, 1]

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64).reshape(-1, 3)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int32).reshape(-1, 3)
        colors = np.asarray(self.face_colors, dtype=np.float32)
        if colors.size == 0 and len(self.faces):
            colors = np.full((len(self.faces), 3), 0.7, dtype=np.float32)
        self.face_colors = np.ascontiguousarray(colors).reshape(-1, 3)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) array: minimum and maximum corner."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def face_normals(self) -> np.ndarray:
        """Unit normals (zero for degenerate faces), from the winding order."""
        tri = self.vertices[self.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)

    @staticmethod
    def concatenate(meshes: list[TriangleMesh]) -> TriangleMesh:
        offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
        return TriangleMesh(
            np.concatenate([m.vertices for m in meshes]),
            np.concatenate([m.faces + o for m, o in zip(meshes, offsets, strict=True)]),
            np.concatenate([m.face_colors for m in meshes]),
        )


@dataclass(frozen=True)
class Box:
    """An axis-aligned solid box in metres, with the colour and kind it was made for."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    color: tuple[float, float, float] = (0.7, 0.7, 0.7)
    kind: str = "wall"
    meta: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def size(self) -> np.ndarray:
        return np.subtract(self.hi, self.lo)

    @property
    def center(self) -> np.ndarray:
        return (np.asarray(self.lo) + np.asarray(self.hi)) / 2


def boxes_to_mesh(boxes: list[Box]) -> TriangleMesh:
    """One closed, outward-oriented 12-triangle box per input box (vertices not shared)."""
    if not boxes:
        return TriangleMesh(np.zeros((0, 3)), np.zeros((0, 3), np.int32), np.zeros((0, 3)))
    lo = np.array([b.lo for b in boxes], dtype=float)
    hi = np.array([b.hi for b in boxes], dtype=float)
    verts = lo[:, None, :] + _BOX_CORNERS[None] * (hi - lo)[:, None, :]
    faces = _BOX_FACES[None] + 8 * np.arange(len(boxes), dtype=np.int32)[:, None, None]
    colors = np.repeat(np.array([b.color for b in boxes], dtype=np.float32), 12, axis=0)
    return TriangleMesh(verts.reshape(-1, 3), faces.reshape(-1, 3), colors)


def boxes_overlap(a: Box, b: Box, tol: float = 1e-9) -> bool:
    """True when two boxes share positive volume (touching faces do not count)."""
    return bool(np.all(np.minimum(a.hi, b.hi) - np.maximum(a.lo, b.lo) > tol))
