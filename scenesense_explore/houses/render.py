"""Top-down pictures of houses, cut below the ceiling, by orthographic ray casting."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scenesense_explore.houses.geometry import boxes_to_mesh
from scenesense_explore.houses.house import House


def top_down_image(house: House, resolution: float = 0.02, cut_height: float = 1.95) -> np.ndarray:
    """(H, W, 3) float RGB in [0, 1] looking straight down from ``cut_height`` metres; row 0 is
    the largest y so the picture reads like a map. As on an architect's plan, solids cut by the
    viewing plane (walls, tall furniture) are drawn dark; unhit pixels are white."""
    import open3d as o3d

    mesh = house.mesh
    if house.boxes is not None:  # procedural: leave the ceiling out of the picture
        mesh = boxes_to_mesh([b for b in house.boxes if b.kind != "ceiling"])
    (x0, y0, _), (x1, y1, _) = mesh.bounds
    xs = np.arange(x0, x1, resolution) + resolution / 2
    ys = np.arange(y1, y0, -resolution) - resolution / 2
    gx, gy = np.meshgrid(xs, ys)
    rays = np.zeros((*gx.shape, 6), dtype=np.float32)
    rays[..., 0], rays[..., 1], rays[..., 2], rays[..., 5] = gx, gy, cut_height, -1.0
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(mesh.vertices.astype(np.float32), mesh.faces.astype(np.uint32))
    hit = scene.cast_rays(o3d.core.Tensor(rays))
    rays[..., 5] = 1.0  # looking up: meeting the top of a solid from below means we are inside it
    up = scene.cast_rays(o3d.core.Tensor(rays))
    prim = hit["primitive_ids"].numpy().astype(np.int64)
    depth = hit["t_hit"].numpy()
    valid = np.isfinite(depth)
    img = np.ones((*gx.shape, 3))
    height = cut_height - depth[valid]
    shade = 0.7 + 0.3 * np.clip(height / 2.0, 0, 1)
    img[valid] = mesh.face_colors[prim[valid]] * shade[:, None]
    inside = np.isfinite(up["t_hit"].numpy()) & (up["primitive_normals"].numpy()[..., 2] > 0)
    prim_up = up["primitive_ids"].numpy().astype(np.int64)
    img[inside] = 0.25 * mesh.face_colors[prim_up[inside]] + 0.1
    return np.clip(img, 0, 1)


def save_house_picture(house: House, path: str | Path, title: str | None = None) -> Path:
    """PNG of the house from above with room names and the start pose."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    img = top_down_image(house)
    (x0, y0, _), (x1, y1, _) = house.mesh.bounds
    fig, ax = plt.subplots(figsize=(8, 8 * (y1 - y0) / max(x1 - x0, 1e-6) + 0.6), dpi=110)
    ax.imshow(img, extent=(x0, x1, y0, y1), interpolation="nearest")
    for room in house.rooms:
        cx, cy = (room.rect[0] + room.rect[2]) / 2, (room.rect[1] + room.rect[3]) / 2
        ax.text(
            cx,
            cy,
            room.name,
            ha="center",
            va="center",
            fontsize=8,
            alpha=0.8,
            bbox={"boxstyle": "round", "fc": "white", "alpha": 0.6, "lw": 0},
        )
    sx, sy, yaw = house.start_pose
    ax.plot(sx, sy, "o", color="tab:red", ms=8)
    ax.arrow(sx, sy, 0.6 * np.cos(yaw), 0.6 * np.sin(yaw), color="tab:red", width=0.05)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{house.name}: {house.floor_area:.0f} m² floor, start in red")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
