"""Seeded procedural houses: a hallway plan with rooms, doors and furniture placed along walls,
and the large worlds of ``buildings.py`` (apartments, office floors) furnished the same way.

Every house is built from non-overlapping axis-aligned boxes, so its mesh is a set of closed
boxes, its ground truth is exact, and MuJoCo can use the same boxes as collision geoms.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from scenesense_explore.houses.buildings import (
    APARTMENT,
    OFFICE,
    BuildingConfig,
    Wall,
    plan_building,
)
from scenesense_explore.houses.geometry import Box, boxes_to_mesh
from scenesense_explore.houses.groundtruth import GroundTruth, voxelize_boxes
from scenesense_explore.houses.house import House, Room

Rect = tuple[float, float, float, float]  # x0, y0, x1, y1 in metres

_PALETTE = {
    "floor": (0.62, 0.50, 0.38),
    "ceiling": (0.92, 0.92, 0.90),
    "wall": (0.86, 0.84, 0.78),
    "bed": (0.35, 0.45, 0.70),
    "headboard": (0.45, 0.30, 0.20),
    "sofa": (0.55, 0.25, 0.25),
    "table": (0.60, 0.42, 0.25),
    "chair": (0.30, 0.30, 0.32),
    "shelf": (0.50, 0.35, 0.22),
    "counter": (0.75, 0.75, 0.78),
    "fridge": (0.90, 0.92, 0.95),
    "tv_stand": (0.20, 0.20, 0.22),
    "nightstand": (0.55, 0.40, 0.28),
    "bathtub": (0.95, 0.95, 0.97),
    "toilet": (0.97, 0.97, 0.97),
    "wardrobe": (0.62, 0.52, 0.40),
    "cabinet": (0.55, 0.56, 0.58),
}
# Tables (width, depth, height): free-standing with chairs at both ends of the long sides,
# but the coffee table (no chairs) and the desk (against a wall, one chair in front).
_TABLE_SETS = {
    "coffee_table": (1.0, 0.6, 0.45),
    "dining_set": (1.4, 0.85, 0.75),
    "desk_set": (1.2, 0.6, 0.75),
    "desk_pod": (1.6, 1.4, 0.75),  # two desks face to face: four workstations
    "meeting_table": (1.8, 0.9, 0.75),
}
# What each room kind is furnished with, tried in this order.
_FURNITURE = {
    "living": ["sofa", "shelf", "tv_stand", "coffee_table", "dining_set", "shelf"],
    "kitchen": ["counter", "counter", "fridge", "dining_set"],
    "bathroom": ["bathtub", "vanity", "toilet"],
    "bedroom": ["bed", "nightstand", "wardrobe", "desk_set", "shelf"],
    "hallway": ["console"],
    "corridor": [],
    "study": ["desk_set", "shelf", "shelf"],
    "storage": ["shelf", "shelf", "cabinet", "cabinet"],
    "office": ["desk_set", "shelf", "cabinet"],
    "meeting": ["meeting_table", "tv_stand", "shelf"],
    "open": ["shelf", "cabinet", "cabinet", "shelf"],
    "restroom": ["vanity", "toilet", "toilet"],
}


@dataclass(frozen=True)
class HouseConfig:
    """Parameters of the generator. Lengths in metres, areas in square metres."""

    floor_area: tuple[float, float] = (50.0, 150.0)  # sampled total floor area
    aspect: tuple[float, float] = (1.2, 1.9)  # long side over short side
    wall_height: float = 2.5
    wall_thickness: tuple[float, ...] = (0.1, 0.15, 0.2)
    door_width: float = 0.9
    door_height: float = 2.1
    hallway_width: tuple[float, float] = (1.2, 1.5)
    room_width: tuple[float, float] = (2.6, 4.2)
    ceiling: bool = True
    voxel_size: float = 0.1
    robot_radius: float = 0.25  # connectivity is guaranteed for this robot
    robot_height: float = 1.0
    furniture_tries: int = 25
    # Variety (the defaults draw nothing, so the default houses stay as they are):
    open_plan: float = 0.0  # chance a side room opens onto the hallway over its whole width
    merge_rooms: float = 0.0  # chance the wall between two neighbouring side rooms is left out
    # per house, a density d is drawn: each planned piece of furniture is tried with chance
    # min(d, 1), and once more with chance d - 1 (denser rooms)
    furniture_density: tuple[float, float] = (1.0, 1.0)

    def __post_init__(self) -> None:
        lo, hi = self.floor_area
        if not 40.0 <= lo <= hi <= 200.0:
            raise ValueError(f"floor_area must lie within 40..200 m², got {self.floor_area}")
        if not all(0.05 <= t <= 0.3 for t in self.wall_thickness):
            raise ValueError(f"wall_thickness out of range: {self.wall_thickness}")
        if not (0.0 <= self.open_plan <= 1.0 and 0.0 <= self.merge_rooms <= 1.0):
            raise ValueError("open_plan and merge_rooms are chances in [0, 1]")
        d0, d1 = self.furniture_density
        if not 0.0 <= d0 <= d1 <= 2.0:
            raise ValueError(
                f"furniture_density must lie within 0..2, got {self.furniture_density}"
            )


# Named generator settings. ``wide-thin-bare`` (larger rooms, thin walls, no furniture) is
# the predictor's generalisation set: it is never used for training data, and the training
# settings ``varied`` and ``varied-sparse`` (the same rooms with little or no furniture) keep
# out of its room widths and wall thicknesses.
VARIED = HouseConfig(
    aspect=(1.1, 2.6),
    hallway_width=(1.0, 2.0),
    room_width=(2.2, 4.2),
    open_plan=0.3,
    merge_rooms=0.2,
    furniture_density=(0.3, 1.8),
)
# ``apartment`` and ``office`` are the large worlds (buildings.py: the sources of their figures).
GENERATORS: dict[str, HouseConfig | BuildingConfig] = {
    "default": HouseConfig(),
    "varied": VARIED,
    "varied-sparse": replace(VARIED, furniture_density=(0.0, 0.15)),
    "wide-thin-bare": HouseConfig(
        room_width=(4.4, 6.0), wall_thickness=(0.05, 0.08), furniture_tries=0
    ),
    "apartment": APARTMENT,
    "office": OFFICE,
}


def generator_config(name: str) -> HouseConfig | BuildingConfig:
    """The named generator setting, or a ValueError naming the known ones."""
    if name not in GENERATORS:
        raise ValueError(f"unknown house generator {name!r}; known: {', '.join(GENERATORS)}")
    return GENERATORS[name]


def parse_generator_spec(text: str) -> tuple[str, int]:
    """(generator, seed) of a house spec ``NAME:SEED`` such as ``office:7``; a ValueError
    for an unknown generator or a seed that is not an integer >= 0."""
    name, sep, seed = text.partition(":")
    if not sep:
        raise ValueError(f"a generator house spec is NAME:SEED, got {text!r}")
    generator_config(name)
    if not (seed.isascii() and seed.isdigit()):
        raise ValueError(f"house spec {text!r}: the seed after ':' must be an integer >= 0")
    return name, int(seed)


def _snap(v: float, step: float = 0.05) -> float:
    return round(round(v / step) * step, 4)


def _subtract(span: tuple[float, float], cuts: list[tuple[float, float]]) -> list[tuple]:
    """Parts of a 1-D interval not covered by the cut intervals."""
    parts = [span]
    for c0, c1 in cuts:
        nxt = []
        for a, b in parts:
            if c1 <= a or c0 >= b:
                nxt.append((a, b))
                continue
            if c0 > a:
                nxt.append((a, c0))
            if c1 < b:
                nxt.append((c1, b))
        parts = nxt
    return [(a, b) for a, b in parts if b - a > 1e-6]


def _intersect(span: tuple[float, float], others: list[tuple[float, float]]) -> list[tuple]:
    out = [(max(span[0], a), min(span[1], b)) for a, b in others]
    return [(a, b) for a, b in out if b - a > 1e-6]


class _Builder:
    """Holds the random stream and the growing box list of one house."""

    prefix = "procedural"  # house names: procedural-<seed>

    def __init__(self, seed: int, config: HouseConfig | BuildingConfig) -> None:
        self.rng = np.random.default_rng(seed)
        self.cfg = config
        self.t = float(self.rng.choice(config.wall_thickness))
        self.boxes: list[Box] = []
        self.rooms: list[Room] = []
        self.walls: list[Wall] = []
        self.keepout: list[Rect] = []
        self.furniture_rects: list[Rect] = []

    def color(self, kind: str) -> tuple[float, float, float]:
        base = np.array(_PALETTE[kind])
        return tuple(float(c) for c in np.clip(base + self.rng.uniform(-0.06, 0.06, 3), 0, 1))

    # ---------------------------------------------------------------- plan
    def plan(self) -> tuple[float, float]:
        cfg, rng = self.cfg, self.rng
        area = rng.uniform(*cfg.floor_area)
        aspect = rng.uniform(*cfg.aspect)
        width = _snap(np.sqrt(area * aspect), 0.1)
        depth = _snap(area / width, 0.1)
        hall = _snap(rng.uniform(*cfg.hallway_width), 0.1)
        living = _snap(float(np.clip(rng.uniform(0.28, 0.4) * width, 3.0, 6.5)), 0.1)

        self.walls += [
            Wall(True, 0.0, 0.0, width),
            Wall(True, depth, 0.0, width),
            Wall(False, 0.0, 0.0, depth),
            Wall(False, width, 0.0, depth),
        ]
        two_strips = depth - hall >= 2 * 2.4
        if two_strips:
            south = _snap(rng.uniform(0.42, 0.58) * (depth - hall), 0.1)
            y_hall = south
            strips = [(0.0, south), (south + hall, depth)]
        else:
            y_hall = depth - hall
            strips = [(0.0, y_hall)]
        y_hall_top = y_hall + hall
        half = self.t / 2
        self.walls.append(Wall(False, living, 0.0, depth, [(y_hall + half, y_hall_top - half)]))
        self.rooms.append(Room("living room", "living", (half, half, living - half, depth - half)))
        self.rooms.append(
            Room(
                "hallway",
                "hallway",
                (living + half, y_hall + half, width - half, y_hall_top - half),
            )
        )

        strip_rooms: list[tuple[Rect, Wall]] = []
        for y0, y1 in strips:
            hall_wall_y = y_hall if y1 <= y_hall + 1e-9 else y_hall_top
            wall = Wall(True, hall_wall_y, living, width)
            if abs(hall_wall_y - depth) > 1e-9:
                self.walls.append(wall)
            xs = [living]
            while width - xs[-1] > cfg.room_width[1] + cfg.room_width[0]:
                xs.append(_snap(xs[-1] + rng.uniform(*cfg.room_width), 0.1))
            xs.append(width)
            for x0, x1 in itertools.pairwise(xs):
                if x0 > living and not self._chance(cfg.merge_rooms):
                    self.walls.append(Wall(False, x0, y0, y1))
                strip_rooms.append(((x0 + half, y0 + half, x1 - half, y1 - half), wall))

        kinds = self._room_kinds(len(strip_rooms))
        counts: dict[str, int] = {}
        for (rect, wall), kind in zip(strip_rooms, kinds, strict=True):
            counts[kind] = counts.get(kind, 0) + 1
            name = kind if kind != "bedroom" else f"bedroom {counts[kind]}"
            self.rooms.append(Room(name, kind, rect))
            if self._chance(cfg.open_plan):
                wall.doors.append((rect[0] + 0.15, rect[2] - 0.15))
                continue
            margin = 0.15 + cfg.door_width / 2
            lo, hi = rect[0] + margin, rect[2] - margin
            center = _snap(rng.uniform(lo, hi) if hi > lo else (rect[0] + rect[2]) / 2)
            wall.doors.append((center - cfg.door_width / 2, center + cfg.door_width / 2))
        return width, depth

    def _chance(self, p: float) -> bool:
        """True with chance ``p``; draws nothing when ``p`` is 0 (the default houses)."""
        return p > 0.0 and bool(self.rng.random() < p)

    def _room_kinds(self, n: int) -> list[str]:
        if n <= 2:
            return ["bedroom", "kitchen"][:n][::-1] if n == 2 else ["bedroom"]
        kinds = ["kitchen", "bathroom"] + ["bedroom"] * (n - 2)
        if n >= 4:
            kinds[1], kinds[-1] = kinds[-1], kinds[1]
        return kinds

    # ---------------------------------------------------------------- walls
    def _half(self, wall: Wall) -> float:
        return (self.t if wall.thickness is None else wall.thickness) / 2

    def _overrun(self, wall: Wall, x: float) -> float:
        """How far a horizontal wall runs past its end at ``x``: through the vertical walls
        it meets there (their half thickness), else its own half thickness."""
        meets = [
            self._half(v)
            for v in self.walls
            if not v.horizontal and abs(v.coord - x) < 1e-9 and v.start <= wall.coord <= v.end
        ]
        return max(meets, default=self._half(wall))

    def build_shell(self, width: float, depth: float) -> None:
        cfg = self.cfg
        half = max(self._half(w) for w in self.walls)  # the outer walls' outer faces
        self.boxes.append(
            Box(
                (-half, -half, -cfg.voxel_size),
                (width + half, depth + half, 0.0),
                self.color("floor"),
                "floor",
            )
        )
        if cfg.ceiling:
            self.boxes.append(
                Box(
                    (-half, -half, cfg.wall_height),
                    (width + half, depth + half, cfg.wall_height + 0.1),
                    self.color("ceiling"),
                    "ceiling",
                )
            )
        spans = {
            id(w): (w.start - self._overrun(w, w.start), w.end + self._overrun(w, w.end))
            for w in self.walls
            if w.horizontal
        }
        horizontals = [w for w in self.walls if w.horizontal]
        wall_color = self.color("wall")
        for w in self.walls:
            half = self._half(w)
            span = spans[id(w)] if w.horizontal else (w.start, w.end)
            cuts = (
                []
                if w.horizontal
                else [
                    (h.coord - self._half(h), h.coord + self._half(h))
                    for h in horizontals
                    if spans[id(h)][0] <= w.coord <= spans[id(h)][1]
                ]
            )
            solid = _subtract(span, cuts + w.doors)
            lintel = [p for d in w.doors for p in _subtract(_intersect(span, [d])[0], cuts)]
            for (a, b), z0 in [(p, 0.0) for p in solid] + [(p, cfg.door_height) for p in lintel]:
                if w.horizontal:
                    lo, hi = (a, w.coord - half, z0), (b, w.coord + half, cfg.wall_height)
                else:
                    lo, hi = (w.coord - half, a, z0), (w.coord + half, b, cfg.wall_height)
                self.boxes.append(Box(lo, hi, wall_color, "wall"))
            for d0, d1 in w.doors:  # keep door approaches clear of furniture on both sides
                reach = 1.0
                if w.horizontal:
                    self.keepout.append((d0, w.coord - reach, d1, w.coord + reach))
                else:
                    self.keepout.append((w.coord - reach, d0, w.coord + reach, d1))

    # ---------------------------------------------------------------- furniture
    def furnish(self) -> None:
        density = self.cfg.furniture_density
        d = 1.0 if density == (1.0, 1.0) else float(self.rng.uniform(*density))
        for room in self.rooms:
            items = self._items(room)
            if d != 1.0:
                keep = [i for i in items if self.rng.random() < d]
                items = keep + [i for i in items if self.rng.random() < d - 1.0]
            for item in items:
                for _ in range(self.cfg.furniture_tries):
                    if self._try_place(item, room.rect):
                        break

    def _items(self, room: Room) -> list[str]:
        """The furniture planned for a room, in the order it is tried."""
        return _FURNITURE[room.kind]

    def _try_place(self, item: str, room: Rect) -> bool:
        rng = self.rng
        specs = {  # width along wall, depth away from wall, height
            "sofa": ((1.6, 2.2), (0.8, 0.95), 0.85),
            "shelf": ((0.8, 1.4), (0.3, 0.4), 1.9),
            "tv_stand": ((1.2, 1.8), (0.4, 0.5), 0.5),
            "counter": ((1.2, 2.6), (0.6, 0.6), 0.9),
            "fridge": ((0.7, 0.8), (0.7, 0.7), 1.85),
            "bathtub": ((1.5, 1.7), (0.7, 0.8), 0.55),
            "vanity": ((0.8, 1.2), (0.5, 0.55), 0.85),
            "toilet": ((0.4, 0.45), (0.65, 0.7), 0.45),
            "bed": ((1.4, 1.8), (1.9, 2.1), 0.5),
            "nightstand": ((0.4, 0.5), (0.4, 0.45), 0.55),
            "wardrobe": ((1.0, 1.8), (0.55, 0.65), 2.0),
            "console": ((0.8, 1.2), (0.25, 0.3), 0.8),
            "cabinet": ((0.4, 0.9), (0.45, 0.6), 1.1),  # filing cabinet
        }
        if item in _TABLE_SETS:
            return self._place_table_set(item, room)
        (w0, w1), (d0, d1), height = specs[item]
        w, d = _snap(rng.uniform(w0, w1)), _snap(rng.uniform(d0, d1))
        side = int(rng.integers(4))  # 0 south, 1 north, 2 west, 3 east wall of the room
        x0, y0, x1, y1 = room
        along = (x0, x1) if side < 2 else (y0, y1)
        if along[1] - along[0] < w + 0.1:
            return False
        a = _snap(rng.uniform(along[0] + 0.02, along[1] - w - 0.02), 0.01)
        rect = {
            0: (a, y0, a + w, y0 + d),
            1: (a, y1 - d, a + w, y1),
            2: (x0, a, x0 + d, a + w),
            3: (x1 - d, a, x1, a + w),
        }[side]
        if not self._inside(rect, room):
            return False
        boxes = self._furniture_boxes(item, rect, side, height)
        return self._commit(rect, boxes)

    def _place_table_set(self, item: str, room: Rect) -> bool:
        rng = self.rng
        w, d, h = _TABLE_SETS[item]
        x0, y0, x1, y1 = room
        margin = 0.7 if item != "desk_set" else 0.0
        if item == "desk_set":  # desk against the south or north wall, chair in front
            side = int(rng.integers(2))
            if x1 - x0 < w + 0.1:
                return False
            a = _snap(rng.uniform(x0 + 0.02, x1 - w - 0.02), 0.01)
            rect = (a, y0, a + w, y0 + d) if side == 0 else (a, y1 - d, a + w, y1)
        else:
            if x1 - x0 < w + 2 * margin or y1 - y0 < d + 2 * margin:
                return False
            # max(): a room exactly as wide as the set rounds to a hair less than zero room
            x_lo, y_lo = x0 + margin + w / 2, y0 + margin + d / 2
            cx = rng.uniform(x_lo, max(x_lo, x1 - margin - w / 2))
            cy = rng.uniform(y_lo, max(y_lo, y1 - margin - d / 2))
            rect = (
                _snap(cx - w / 2, 0.01),
                _snap(cy - d / 2, 0.01),
                _snap(cx + w / 2, 0.01),
                _snap(cy + d / 2, 0.01),
            )
        boxes = self._table(rect, h)
        footprint = rect
        if item != "coffee_table":
            seats = (
                [(rect[0] + 0.15, rect[0] + 0.6)]
                if item == "desk_set"
                else [(rect[0] + 0.1, rect[0] + 0.55), (rect[2] - 0.55, rect[2] - 0.1)]
            )
            sides = ["front"] if item == "desk_set" else ["south", "north"]
            for s0, s1 in seats:
                for s in sides:
                    if s == "front":
                        s = "north" if rect[1] <= y0 + 1e-9 else "south"
                    if s == "south":
                        chair = (s0, rect[1] - 0.35, s1, rect[1] + 0.1)
                        back_side = 0
                    else:
                        chair = (s0, rect[3] - 0.1, s1, rect[3] + 0.35)
                        back_side = 1
                    boxes += self._chair(chair, back_side)
                    footprint = _union(footprint, chair)
        if not self._inside(footprint, room):
            return False
        return self._commit(footprint, boxes)

    def _inside(self, rect: Rect, room: Rect) -> bool:
        return (
            rect[0] >= room[0] - 1e-9
            and rect[1] >= room[1] - 1e-9
            and rect[2] <= room[2] + 1e-9
            and rect[3] <= room[3] + 1e-9
        )

    def _commit(self, rect: Rect, boxes: list[Box]) -> bool:
        def hits(r: Rect, gap: float) -> bool:
            return (
                r[0] < rect[2] + gap
                and rect[0] < r[2] + gap
                and r[1] < rect[3] + gap
                and (rect[1] < r[3] + gap)
            )

        if any(hits(r, 0.0) for r in self.keepout) or any(
            hits(r, 0.05) for r in self.furniture_rects
        ):
            return False
        if not self._still_connected(boxes):
            return False
        self.boxes += boxes
        self.furniture_rects.append(rect)
        return True

    def _still_connected(self, extra: list[Box]) -> bool:
        gt = voxelize_boxes(self.boxes + extra, self.cfg.voxel_size)
        return connectivity_report(gt, self.rooms, self.cfg)[0]

    # ---------------------------------------------------------------- shapes
    def _furniture_boxes(self, item: str, rect: Rect, side: int, height: float) -> list[Box]:
        x0, y0, x1, y1 = rect
        color = self.color(
            "nightstand" if item == "console" else "counter" if item == "vanity" else item
        )
        if item == "bed":  # mattress plus a headboard against the wall
            head = 0.08
            hb, body = _split_rect(rect, side, head)
            return [
                Box((*hb[:2], 0.0), (*hb[2:], 1.0), self.color("headboard"), "bed"),
                Box((*body[:2], 0.0), (*body[2:], height), color, "bed"),
            ]
        if item == "sofa":  # back against the wall, lower seat in front
            back, seat = _split_rect(rect, side, 0.2)
            return [
                Box((*back[:2], 0.0), (*back[2:], height), color, "sofa"),
                Box((*seat[:2], 0.0), (*seat[2:], 0.45), color, "sofa"),
            ]
        return [Box((x0, y0, 0.0), (x1, y1, height), color, item)]

    def _table(self, rect: Rect, height: float) -> list[Box]:
        x0, y0, x1, y1 = rect
        top, leg, inset = 0.04, 0.05, 0.03
        color = self.color("table")
        boxes = [Box((x0, y0, height - top), (x1, y1, height), color, "table")]
        for lx in (x0 + inset, x1 - inset - leg):
            for ly in (y0 + inset, y1 - inset - leg):
                boxes.append(Box((lx, ly, 0.0), (lx + leg, ly + leg, height - top), color, "table"))
        return boxes

    def _chair(self, rect: Rect, back_side: int) -> list[Box]:
        x0, y0, x1, y1 = rect
        seat_h, seat_t, leg = 0.45, 0.04, 0.04
        color = self.color("chair")
        boxes = [Box((x0, y0, seat_h - seat_t), (x1, y1, seat_h), color, "chair")]
        for lx in (x0, x1 - leg):
            for ly in (y0, y1 - leg):
                boxes.append(
                    Box((lx, ly, 0.0), (lx + leg, ly + leg, seat_h - seat_t), color, "chair")
                )
        by0, by1 = (y0, y0 + 0.05) if back_side == 0 else (y1 - 0.05, y1)
        boxes.append(Box((x0, by0, seat_h), (x1, by1, 0.9), color, "chair"))
        return boxes


def _union(a: Rect, b: Rect) -> Rect:
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))


def _split_rect(rect: Rect, side: int, thickness: float) -> tuple[Rect, Rect]:
    """Split a footprint into the strip of given thickness against its wall and the rest."""
    x0, y0, x1, y1 = rect
    if side == 0:
        return (x0, y0, x1, y0 + thickness), (x0, y0 + thickness, x1, y1)
    if side == 1:
        return (x0, y1 - thickness, x1, y1), (x0, y0, x1, y1 - thickness)
    if side == 2:
        return (x0, y0, x0 + thickness, y1), (x0 + thickness, y0, x1, y1)
    return (x1 - thickness, y0, x1, y1), (x0, y0, x1 - thickness, y1)


def connectivity_report(
    gt: GroundTruth, rooms: list[Room], cfg: HouseConfig | BuildingConfig
) -> tuple[bool, np.ndarray, np.ndarray]:
    """(all rooms reachable and no large unreachable pockets, navigable mask, reachable mask).

    Reachability is measured from the largest navigable component, which must touch every
    room; at most 5 % of navigable cells may lie outside it.
    """
    nav = gt.navigable(cfg.robot_radius, cfg.robot_height)
    labels, count = ndimage.label(nav)
    if count == 0:
        return False, nav, nav
    sizes = np.bincount(labels.ravel())[1:]
    reach = labels == (int(np.argmax(sizes)) + 1)
    if reach.sum() < 0.95 * nav.sum():
        return False, nav, reach
    xs, ys = gt.centers(0), gt.centers(1)
    for room in rooms:
        x0, y0, x1, y1 = room.rect
        sub = reach[np.ix_((xs > x0) & (xs < x1), (ys > y0) & (ys < y1))]
        if sub.sum() < 4:
            return False, nav, reach
    return True, nav, reach


class _BuildingBuilder(_Builder):
    """A corridor layout (buildings.py) furnished room by room. Connectivity is checked in
    the room being furnished only: furniture stays inside its room and clear of every
    doorway and open side, so it can cut nothing else off."""

    def __init__(self, seed: int, config: BuildingConfig) -> None:
        super().__init__(seed, config)  # draws the partitions' thickness
        self.outer = float(self.rng.choice(config.exterior_thickness))
        self.prefix = config.name
        self.portals: dict[str, list] = {}
        self._placed: dict[str, list[Box]] = {}
        self._room: Room | None = None
        self._shell: tuple[list[Box], np.ndarray, np.ndarray] | None = None

    def plan(self) -> tuple[float, float]:
        layout = plan_building(self.rng, self.cfg, self.t, self.outer)
        self.walls, self.rooms, self.portals = layout.walls, layout.rooms, layout.portals
        self.keepout += layout.keepout
        return layout.width, layout.depth

    def _items(self, room: Room) -> list[str]:
        """Office density: a desk pod (four workstations) per ``4 * workstation_m2`` of open
        plan, a second desk in offices of 1.5 workstation areas or more."""
        per = self.cfg.workstation_m2
        if room.kind == "open":
            return ["desk_pod"] * max(1, round(room.area / (4 * per))) + _FURNITURE["open"]
        if room.kind == "office":
            return ["desk_set"] * max(0, int(room.area // (1.5 * per)) - 1) + _FURNITURE["office"]
        return _FURNITURE[room.kind]

    def furnish(self) -> None:
        shell = list(self.boxes)
        lo = np.array([b.lo for b in shell])
        hi = np.array([b.hi for b in shell])
        self._shell = (shell, lo, hi)
        super().furnish()

    def _commit(self, rect: Rect, boxes: list[Box]) -> bool:
        self._room = next(r for r in self.rooms if self._inside(rect, r.rect))
        if not super()._commit(rect, boxes):
            return False
        self._placed.setdefault(self._room.name, []).extend(boxes)
        return True

    def _still_connected(self, extra: list[Box]) -> bool:
        """The room's navigable cells stay one piece (95 % of them) that reaches every
        doorway and open side of the room."""
        cfg, room = self.cfg, self._room
        x0, y0, x1, y1 = room.rect
        m = cfg.robot_radius + 2 * cfg.voxel_size  # every obstacle that can block a cell
        lo_w, hi_w = (x0 - m, y0 - m), (x1 + m, y1 + m)
        top = cfg.robot_height + cfg.voxel_size
        shell, lo, hi = self._shell
        near = np.flatnonzero(
            (lo[:, 0] < hi_w[0])
            & (hi[:, 0] > lo_w[0])
            & (lo[:, 1] < hi_w[1])
            & (hi[:, 1] > lo_w[1])
            & (lo[:, 2] < top)
        )
        boxes = [_clip(b, lo_w, hi_w, top) for b in [shell[i] for i in near]]
        boxes += self._placed.get(room.name, []) + extra
        gt = voxelize_boxes(boxes, cfg.voxel_size)
        nav = gt.navigable(cfg.robot_radius, cfg.robot_height)
        xs, ys = gt.centers(0), gt.centers(1)
        inside = ((xs > x0) & (xs < x1))[:, None] & ((ys > y0) & (ys < y1))[None, :]
        labels, _ = ndimage.label(nav & inside)
        reached: set[int] = set()
        for horizontal, coord, a, b in self.portals[room.name]:
            along, across = (xs, ys) if horizontal else (ys, xs)
            near_a = (along > a) & (along < b)
            near_c = np.abs(across - coord) < 0.8
            mask = (
                near_a[:, None] & near_c[None, :]
                if horizontal
                else near_c[:, None] & near_a[None, :]
            )
            hit = np.unique(labels[mask])
            if not hit[hit > 0].size:
                return False
            reached.update(hit[hit > 0].tolist())
        if len(reached) != 1:
            return False
        return (labels == reached.pop()).sum() >= 0.95 * (labels > 0).sum()


def _clip(box: Box, lo: tuple[float, float], hi: tuple[float, float], top: float) -> Box:
    """The part of a box inside an xy window and below ``top``."""
    return Box(
        (max(box.lo[0], lo[0]), max(box.lo[1], lo[1]), box.lo[2]),
        (min(box.hi[0], hi[0]), min(box.hi[1], hi[1]), min(box.hi[2], top)),
        box.color,
        box.kind,
    )


def generate_house(seed: int, config: HouseConfig | BuildingConfig | None = None) -> House:
    """Build the house of this seed: identical for the same seed and config."""
    cfg = config or HouseConfig()
    builder = (_BuildingBuilder if isinstance(cfg, BuildingConfig) else _Builder)(seed, cfg)
    width, depth = builder.plan()
    builder.build_shell(width, depth)
    gt0 = voxelize_boxes(builder.boxes, cfg.voxel_size)
    ok, _, _ = connectivity_report(gt0, builder.rooms, cfg)
    if not ok:
        raise RuntimeError(f"house {seed}: empty plan is not connected (generator bug)")
    builder.furnish()
    gt = voxelize_boxes(builder.boxes, cfg.voxel_size)
    ok, _, reach = connectivity_report(gt, builder.rooms, cfg)
    if not ok:
        raise RuntimeError(f"house {seed}: furniture cut the plan apart (generator bug)")
    start = _start_pose(gt, reach, builder.rooms, builder.rng, cfg)
    return House(
        name=f"{builder.prefix}-{seed}",
        mesh=boxes_to_mesh(builder.boxes),
        ground_truth=gt,
        start_pose=start,
        rooms=builder.rooms,
        boxes=builder.boxes,
        seed=seed,
    )


def _start_pose(gt, reach, rooms, rng, cfg) -> np.ndarray:
    """A reachable pose with at least 0.2 m spare clearance, in the hallway or living room."""
    clearance = ndimage.distance_transform_edt(reach) * gt.voxel_size
    ok = reach & (clearance > 0.2 + gt.voxel_size)
    xs, ys = gt.centers(0), gt.centers(1)
    common = [r for r in rooms if r.kind in ("hallway", "living", "corridor")]
    mask = np.zeros_like(ok)
    for room in common:
        x0, y0, x1, y1 = room.rect
        mask[np.ix_((xs > x0) & (xs < x1), (ys > y0) & (ys < y1))] = True
    cand = np.argwhere(ok & mask)
    if len(cand) == 0:
        cand = np.argwhere(reach)
    i, j = cand[int(rng.integers(len(cand)))]
    return np.array([xs[i], ys[j], rng.uniform(-np.pi, np.pi)])
