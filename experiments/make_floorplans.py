"""Office-like floor plans for the generalisation checks: a different generator from the
procedural houses (recursive splits of a large rectangle, 0.1 m walls, one door per wall with
0.8 m kept clear on both sides so that no later wall ends inside a doorway, no furniture),
written as PNG occupancy images (white free, black wall, 0.05 m pixels), the format of KTH
and HouseExpo.

    python experiments/make_floorplans.py --count 4 --out experiments/data/floorplans
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

PIXEL_M = 0.05
WALL_PX = 2  # 0.1 m
DOOR_PX = 18  # 0.9 m
MIN_ROOM_PX = 60  # 3 m
DOOR_CLEAR_PX = 16  # 0.8 m kept clear on both sides of a door, as in a real doorway


def plan(rng: np.random.Generator, width_m: float, depth_m: float) -> np.ndarray:
    """(rows, cols) uint8 image; row 0 is the largest y."""
    h, w = round(depth_m / PIXEL_M), round(width_m / PIXEL_M)
    img = np.full((h, w), 255, np.uint8)
    img[:WALL_PX], img[-WALL_PX:], img[:, :WALL_PX], img[:, -WALL_PX:] = 0, 0, 0, 0
    doors: list[tuple[int, int, int, int]] = []
    _split(img, rng, 0, h, 0, w, doors)
    for r0, r1, c0, c1 in doors:  # a later wall must not end inside an earlier doorway
        img[max(r0, WALL_PX) : min(r1, h - WALL_PX), max(c0, WALL_PX) : min(c1, w - WALL_PX)] = 255
    return img


def _split(img, rng, r0, r1, c0, c1, doors) -> None:
    """Split the room [r0, r1) x [c0, c1) by a wall with a door, recursively; ``doors``
    collects each doorway's clear zone (rows, columns)."""
    tall, wide = r1 - r0, c1 - c0
    horizontal = tall > wide if abs(tall - wide) > 20 else bool(rng.integers(2))
    span = tall if horizontal else wide
    if span < 2 * MIN_ROOM_PX or rng.random() < 0.15 * (span < 3 * MIN_ROOM_PX):
        return
    at = int(rng.integers(MIN_ROOM_PX, span - MIN_ROOM_PX))
    if horizontal:
        r = r0 + at
        img[r : r + WALL_PX, c0:c1] = 0
        d = int(rng.integers(c0 + WALL_PX + 4, c1 - DOOR_PX - 4))
        img[r : r + WALL_PX, d : d + DOOR_PX] = 255
        doors.append((r - DOOR_CLEAR_PX, r + WALL_PX + DOOR_CLEAR_PX, d, d + DOOR_PX))
        _split(img, rng, r0, r, c0, c1, doors)
        _split(img, rng, r + WALL_PX, r1, c0, c1, doors)
    else:
        c = c0 + at
        img[r0:r1, c : c + WALL_PX] = 0
        d = int(rng.integers(r0 + WALL_PX + 4, r1 - DOOR_PX - 4))
        img[d : d + DOOR_PX, c : c + WALL_PX] = 255
        doors.append((d, d + DOOR_PX, c - DOOR_CLEAR_PX, c + WALL_PX + DOOR_CLEAR_PX))
        _split(img, rng, r0, r1, c0, c, doors)
        _split(img, rng, r0, r1, c + WALL_PX, c1, doors)


def main() -> None:
    from PIL import Image

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("experiments/data/floorplans"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for i in range(args.count):
        rng = np.random.default_rng([args.seed, i])
        image = plan(rng, rng.uniform(12.0, 18.0), rng.uniform(9.0, 13.0))
        Image.fromarray(image).save(args.out / f"office_{i:02d}.png")
        print(args.out / f"office_{i:02d}.png", image.shape)


if __name__ == "__main__":
    main()
