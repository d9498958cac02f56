"""Corridor layouts for large worlds: apartments and office floors.

A floor is a stack of bands along y, each a row of rooms, a corridor and a row of rooms (the
double-loaded corridor of most office and apartment buildings). Cross corridors join
neighbouring corridors through the two back-to-back rows between them (two or more make a
loop), open-plan areas take runs of one row or of two back-to-back rows (those open onto two
corridors: another loop), end rooms close the corridors' west or east ends (one spanning two
bands joins their corridors), and neighbouring rooms may share an inner door (a suite).
Every other room is a dead end with one door.

The plan is a tiling of the footprint by rectangular cells (integer decimetres while
planning); a wall stands on every cell edge between two spaces that are not opened onto each
other and along the footprint, and doors are cut into chosen edges. The procedural builder
turns these walls into boxes, so the ground truth stays exact.
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from scenesense_explore.houses.house import Room

Rect = tuple[float, float, float, float]  # x0, y0, x1, y1 in metres
Portal = tuple[bool, float, float, float]  # horizontal, coordinate, start, end (metres)
CORRIDOR = "corridor"  # the space every corridor cell belongs to
_DOOR_CLEAR_M = 0.1  # metres between a door and the wall at the end of its edge


@dataclass
class Wall:
    """A straight wall on a centre line; ``thickness`` None takes the house's own."""

    horizontal: bool  # runs along x
    coord: float  # y for horizontal walls, x for vertical walls
    start: float
    end: float
    doors: list[tuple[float, float]] = field(default_factory=list)
    thickness: float | None = None  # metres


@dataclass(frozen=True)
class BuildingConfig:
    """A corridor-layout generator setting. Lengths in metres, areas in square metres,
    chances in [0, 1]; (lo, hi) pairs are drawn uniformly, tuples of values by choice."""

    name: str  # the houses' name prefix (apartment-7, office-7)
    floor_area: tuple[float, float]  # room floor (sum of the room rectangles, corridors too)
    rooms: tuple[int, int]  # rooms other than corridors
    bands: tuple[int, int]  # parallel corridors, each with a row of rooms on both sides
    aspect: tuple[float, float]  # preferred width (along the corridors) over depth
    corridor_width: tuple[float, float]  # between the corridor's wall centre lines
    room_depth: tuple[float, float]  # away from the corridor
    room_width: tuple[float, float]  # along the corridor
    end_rooms: tuple[float, float]  # chance of end rooms at the corridors' west / east end
    end_width: tuple[float, float]
    end_open: float  # chance an end room opens onto its corridor over the corridor's width
    open_areas: tuple[int, int]  # open-plan areas in the rows
    open_width: tuple[float, float]  # along the corridor
    open_front: float  # chance an open area has no wall towards the corridor (else doors)
    cross_corridors: tuple[int, int]  # between each pair of neighbouring corridors
    suite: float  # chance two neighbouring rooms of a row share an inner door
    main_kind: str  # kind of the rooms the mix leaves over
    end_kind: str  # kind of the end rooms
    room_mix: tuple[tuple[str, int, float], ...] = ()  # (kind, at least, share of the rooms)
    wide_kind: str | None = None  # kind of rooms wider than room_width allows (the last slot)
    door_width: tuple[float, float] = (0.8, 1.2)
    door_height: float = 2.1
    wall_thickness: tuple[float, ...] = (0.08, 0.1, 0.12)  # partitions, one per floor
    exterior_thickness: tuple[float, ...] = (0.2, 0.25, 0.3)  # outer walls, one per floor
    wall_height: float = 2.5
    ceiling: bool = True
    voxel_size: float = 0.1
    robot_radius: float = 0.25  # connectivity is guaranteed for this robot
    robot_height: float = 1.0
    furniture_tries: int = 25
    furniture_density: tuple[float, float] = (1.0, 1.0)  # as HouseConfig's
    workstation_m2: float = 10.0  # open-plan floor per workstation (a desk pod seats 4)
    plan_tries: int = 80  # plans drawn until one meets floor_area and rooms

    def __post_init__(self) -> None:
        pairs = {
            "floor_area": self.floor_area,
            "corridor_width": self.corridor_width,
            "room_depth": self.room_depth,
            "room_width": self.room_width,
            "end_width": self.end_width,
            "open_width": self.open_width,
            "door_width": self.door_width,
        }
        for key, (lo, hi) in pairs.items():
            if not 0 < lo <= hi:
                raise ValueError(f"{key} must be 0 < lo <= hi, got {(lo, hi)}")
        if self.door_width[0] < 2 * (self.robot_radius + self.voxel_size):
            raise ValueError(f"door_width {self.door_width} m is too narrow for the robot")
        if self.corridor_width[0] < self.door_width[0] + 2 * _DOOR_CLEAR_M + max(
            self.wall_thickness
        ):
            raise ValueError("corridor_width must fit a door at the corridor's end")
        if self.room_width[0] < self.door_width[1] + 2 * _DOOR_CLEAR_M + max(
            self.exterior_thickness
        ):
            raise ValueError("room_width must fit the widest door")
        for key, (lo, hi) in {
            "rooms": self.rooms,
            "bands": self.bands,
            "open_areas": self.open_areas,
            "cross_corridors": self.cross_corridors,
        }.items():
            if not 0 <= lo <= hi:
                raise ValueError(f"{key} must be 0 <= lo <= hi, got {(lo, hi)}")
        if self.bands[0] < 1 or self.cross_corridors[0] < 1 < self.bands[1]:
            raise ValueError("a floor needs a corridor, and neighbouring corridors a join")
        chances = (*self.end_rooms, self.end_open, self.open_front, self.suite)
        if not all(0.0 <= p <= 1.0 for p in chances):
            raise ValueError("end_rooms, end_open, open_front and suite are chances in [0, 1]")
        if not all(0.05 <= t <= 0.35 for t in self.wall_thickness + self.exterior_thickness):
            raise ValueError("wall thicknesses must lie within 0.05..0.35 m")


@dataclass
class Layout:
    """A planned floor: walls on centre lines (exterior lines at 0 and ``width`` /
    ``depth``), rooms (interior rectangles), each room's doorways and open sides, and the
    open sides' clear zones (doors get theirs from the builder)."""

    width: float
    depth: float
    walls: list[Wall]
    rooms: list[Room]
    portals: dict[str, list[Portal]]
    keepout: list[Rect]


@dataclass
class _Cell:
    rect: tuple[int, int, int, int]  # decimetres
    space: str
    kind: str


def _dm(v: float) -> int:
    return round(v * 10)


def _m(v: int | float) -> float:
    return round(v / 10, 4)


def plan_building(
    rng: np.random.Generator, cfg: BuildingConfig, inner: float, outer: float
) -> Layout:
    """A layout meeting ``cfg.floor_area`` and ``cfg.rooms``: plans are drawn until one does
    (``inner`` and ``outer``: the partitions' and outer walls' thickness, metres)."""
    for _ in range(cfg.plan_tries):
        layout = _draw(rng, cfg, inner, outer)
        if layout is None:
            continue
        rooms = [r for r in layout.rooms if r.kind != CORRIDOR]
        area = sum(r.area for r in layout.rooms)
        if cfg.rooms[0] <= len(rooms) <= cfg.rooms[1] and (
            cfg.floor_area[0] <= area <= cfg.floor_area[1]
        ):
            return layout
    raise RuntimeError(f"{cfg.name}: no plan met the floor area and room count ranges")


def _draw(
    rng: np.random.Generator, cfg: BuildingConfig, inner: float, outer: float
) -> Layout | None:
    """One random plan (None when the draw leaves no room for the rows)."""
    corridor = _dm(rng.uniform(*cfg.corridor_width))
    depth_dm = _dm(rng.uniform(*cfg.room_depth))
    band = 2 * depth_dm + corridor
    gross = rng.uniform(*cfg.floor_area) * 100 / 0.95  # dm²; walls take about 5 %
    ends = [_dm(rng.uniform(*cfg.end_width)) if rng.random() < p else 0 for p in cfg.end_rooms]

    def off(n: int) -> float:  # how far n bands' width over depth is from the range
        ratio = gross / (n * band) ** 2
        return max(np.log(cfg.aspect[0] / ratio), np.log(ratio / cfg.aspect[1]), 0.0)

    counts = range(cfg.bands[0], cfg.bands[1] + 1)
    fitting = [n for n in counts if off(n) == 0.0]
    n = int(rng.choice(fitting)) if fitting else min(counts, key=off)
    depth = n * band
    width = round(gross / depth)
    rmin, rmax = _dm(cfg.room_width[0]), _dm(cfg.room_width[1])
    x0, x1 = ends[0], width - ends[1]
    if x1 - x0 < 2 * rmin:
        return None

    cells: list[_Cell] = []
    links: list[tuple[str, str, str]] = []  # (space, space, "one" | "each" | "open")
    rows: dict[tuple[int, str], tuple[int, int]] = {}  # (band, side) -> y0, y1 (dm)
    free: dict[tuple[int, str], list[tuple[int, int]]] = {}  # the rows' unused x spans
    for k in range(n):
        y = k * band
        rows[(k, "S")], rows[(k, "N")] = (y, y + depth_dm), (y + depth_dm + corridor, y + band)
        free[(k, "S")], free[(k, "N")] = [(x0, x1)], [(x0, x1)]
        cells.append(_Cell((x0, y + depth_dm, x1, y + depth_dm + corridor), CORRIDOR, CORRIDOR))

    for k in range(n - 1):  # cross corridors through rows (k, N) and (k + 1, S)
        pair = [(k, "N"), (k + 1, "S")]
        joins = int(rng.integers(cfg.cross_corridors[0], cfg.cross_corridors[1] + 1))
        placed = 0
        for _ in range(joins):
            a = _place(free, pair, corridor, rmin, rng, ends=(x0, x1))
            if a is not None:
                y0, y1 = rows[pair[0]][0], rows[pair[1]][1]
                cells.append(_Cell((a, y0, a + corridor, y1), CORRIDOR, CORRIDOR))
                placed += 1
        if placed == 0:
            return None  # neighbouring corridors must meet

    spaces = 0

    def space(kind: str) -> str:
        nonlocal spaces
        spaces += 1
        return f"{kind}#{spaces}"

    groups = [[(k, side)] for k in range(n) for side in "SN"]
    groups += [[(k, "N"), (k + 1, "S")] for k in range(n - 1)]  # back-to-back rows
    for _ in range(int(rng.integers(cfg.open_areas[0], cfg.open_areas[1] + 1))):
        keys = groups[int(rng.integers(len(groups)))]
        w = _dm(rng.uniform(*cfg.open_width))
        a = _place(free, keys, w, rmin, rng)
        if a is None:
            continue
        sid = space("open")
        cells.append(_Cell((a, rows[keys[0]][0], a + w, rows[keys[-1]][1]), sid, "open"))
        links.append((sid, CORRIDOR, "open" if rng.random() < cfg.open_front else "each"))

    plain: list[_Cell] = []
    for key in sorted(free):
        y0, y1 = rows[key]
        for lo, hi in free[key]:
            xs = [lo]
            while hi - xs[-1] > rmax + rmin:
                xs.append(xs[-1] + _dm(rng.uniform(*cfg.room_width)))
            if hi - xs[-1] > rmax and hi - xs[-1] >= 2 * rmin:  # two rooms where they fit
                xs.append((xs[-1] + hi) // 2)
            xs.append(hi)
            row = []
            for a, b in itertools.pairwise(xs):
                wide = cfg.wide_kind is not None and b - a > rmax
                row.append(_Cell((a, y0, b, y1), space("room"), cfg.wide_kind if wide else ""))
                links.append((row[-1].space, CORRIDOR, "one"))
            for left, right in itertools.pairwise(row):
                if rng.random() < cfg.suite:
                    links.append((left.space, right.space, "one"))
            plain += row

    for zone0, zone1 in [(0, x0), (x1, width)]:
        start = 0
        for k in range(1, n + 1) if zone1 > zone0 else ():
            if k == n or rng.random() < 0.5:  # an end room spans one band or more
                sid = space("end")
                cells.append(_Cell((zone0, start * band, zone1, k * band), sid, cfg.end_kind))
                links.append((sid, CORRIDOR, "open" if rng.random() < cfg.end_open else "each"))
                start = k

    _assign_kinds(rng, [c for c in plain if not c.kind], cfg)
    return _build(rng, cells + plain, links, (width, depth), (inner, outer), cfg)


def _place(free, keys, width: int, rmin: int, rng, ends=None) -> int | None:
    """A start (dm) for a run of ``width`` free in every row of ``keys`` that leaves
    pieces of 0 or at least ``rmin`` in each (0 only at the rows' ``ends`` where given);
    the run is then taken from those rows."""
    if not free[keys[0]]:
        return None
    lo, hi = min(a for a, _ in free[keys[0]]), max(b for _, b in free[keys[0]])
    starts = [
        s
        for s in range(lo, hi - width + 1)
        if all(_fits(free[k], s, s + width, rmin, ends) for k in keys)
    ]
    if not starts:
        return None
    s = starts[int(rng.integers(len(starts)))]
    for key in keys:
        pieces = [p for a, b in free[key] for p in ((a, min(b, s)), (max(a, s + width), b))]
        free[key] = [(a, b) for a, b in pieces if b > a]
    return s


def _fits(spans, a: int, b: int, rmin: int, ends=None) -> bool:
    """[a, b) lies in one span and leaves pieces of 0 (at ``ends`` only, where given) or
    at least ``rmin`` of it."""
    for lo, hi in spans:
        if lo <= a and b <= hi:
            flush_lo = a == lo and (ends is None or lo == ends[0])
            flush_hi = b == hi and (ends is None or hi == ends[1])
            return (flush_lo or a - lo >= rmin) and (flush_hi or hi - b >= rmin)
    return False


def _assign_kinds(rng: np.random.Generator, cells: list[_Cell], cfg: BuildingConfig) -> None:
    """The room mix: each (kind, at least, share) takes that many rooms at random; the
    rest are ``main_kind``."""
    order = [cells[i] for i in rng.permutation(len(cells))]
    for cell in order:
        cell.kind = cfg.main_kind
    taken = 0
    for kind, least, share in cfg.room_mix:
        count = max(least, round(share * len(cells)))
        for cell in order[taken : taken + count]:
            cell.kind = kind
        taken += count


def _build(rng, cells, links, size, thickness, cfg: BuildingConfig) -> Layout:
    """Walls, doors, rooms and portals of a tiling (``size`` in dm, ``thickness``: the
    partitions' and outer walls', metres)."""
    inner, outer = thickness
    edges = _edges(cells, size)
    opened = {frozenset((a, b)) for a, b, how in links if how == "open"}
    segments: dict[tuple[bool, int, float], list[tuple[int, int]]] = defaultdict(list)
    inset = [[0.0] * 4 for _ in cells]  # half thickness on the west, south, east, north side
    shared: dict[frozenset, list[tuple[bool, int, int, int]]] = defaultdict(list)
    for i, j, horizontal, coord, a, b in edges:
        lo_i, hi_i = (1, 3) if horizontal else (0, 2)
        if j is None:  # along the footprint
            segments[(horizontal, coord, outer)].append((a, b))
            inset[i][hi_i if coord > 0 else lo_i] = outer / 2
            continue
        pair = frozenset((cells[i].space, cells[j].space))
        shared[pair].append((horizontal, coord, a, b))
        if pair not in opened:
            segments[(horizontal, coord, inner)].append((a, b))
            inset[i][hi_i] = inset[j][lo_i] = inner / 2
    walls = [
        Wall(horizontal, _m(coord), _m(a), _m(b), thickness=t)
        for (horizontal, coord, t), spans in segments.items()
        for a, b in _merge(spans)
    ]

    portals: dict[str, list[Portal]] = defaultdict(list)
    keepout: list[Rect] = []
    for a, b, how in links:
        if how == "open":
            for horizontal, coord, s0, s1 in shared[frozenset((a, b))]:
                portal = (horizontal, _m(coord), _m(s0), _m(s1))
                portals[a].append(portal)
                portals[b].append(portal)
                keepout.append(_clear_zone(portal))
            continue
        door = rng.uniform(*cfg.door_width)
        spots = []
        for horizontal, coord, s0, s1 in shared[frozenset((a, b))]:
            end = size[0] if horizontal else size[1]
            lo = _m(s0) + _DOOR_CLEAR_M + (outer if s0 == 0 else inner) / 2
            hi = _m(s1) - _DOOR_CLEAR_M - (outer if s1 == end else inner) / 2
            width = min(door, hi - lo)
            if width >= cfg.door_width[0] - 1e-9:
                spots.append((horizontal, _m(coord), lo, hi, width))
        if not spots:
            raise RuntimeError(f"no edge between {a} and {b} fits a door (planner bug)")
        if how == "one":
            spots = [spots[int(rng.integers(len(spots)))]]
        for horizontal, coord, lo, hi, width in spots:
            center = round(rng.uniform(lo + width / 2, hi - width / 2) * 20) / 20  # 5 cm
            d0 = round(min(max(center - width / 2, lo), hi - width), 4)
            door_span = (d0, round(d0 + width, 4))
            wall = next(
                w
                for w in walls
                if w.horizontal == horizontal
                and w.coord == coord
                and w.start <= door_span[0]
                and door_span[1] <= w.end
            )
            wall.doors.append(door_span)
            portals[a].append((horizontal, coord, *door_span))
            portals[b].append((horizontal, coord, *door_span))

    counts: dict[str, int] = defaultdict(int)
    rooms: list[Room] = []
    names: dict[str, str] = {}
    for cell, (w, s, e, n) in zip(cells, inset, strict=True):
        counts[cell.kind] += 1
        name = f"{cell.kind} {counts[cell.kind]}"
        x0, y0, x1, y1 = (_m(v) for v in cell.rect)
        rooms.append(Room(name, cell.kind, (x0 + w, y0 + s, x1 - e, y1 - n)))
        names[cell.space] = name
    named = {names[sid]: p for sid, p in portals.items() if sid != CORRIDOR}
    return Layout(_m(size[0]), _m(size[1]), walls, rooms, named, keepout)


def _edges(cells: list[_Cell], size: tuple[int, int]):
    """Every edge piece of the tiling: (cell below or west, the cell across or None along
    the footprint, horizontal, coordinate, start, end), decimetres."""
    out = []
    for horizontal in (True, False):
        lo_i, hi_i, a_i, b_i = (1, 3, 0, 2) if horizontal else (0, 2, 1, 3)
        limit = size[1] if horizontal else size[0]
        ending, starting = defaultdict(list), defaultdict(list)
        for i, c in enumerate(cells):
            ending[c.rect[hi_i]].append(i)
            starting[c.rect[lo_i]].append(i)
        for coord in (0, limit):
            for i in starting[0] if coord == 0 else ending[limit]:
                out.append((i, None, horizontal, coord, cells[i].rect[a_i], cells[i].rect[b_i]))
        for coord in sorted(ending):
            for i in ending[coord] if 0 < coord < limit else ():
                for j in starting[coord]:
                    ri, rj = cells[i].rect, cells[j].rect
                    a, b = max(ri[a_i], rj[a_i]), min(ri[b_i], rj[b_i])
                    if b > a and cells[i].space != cells[j].space:
                        out.append((i, j, horizontal, coord, a, b))
    return out


def _merge(spans: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Touching or overlapping spans joined."""
    out: list[list[int]] = []
    for a, b in sorted(spans):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def _clear_zone(portal: Portal, reach: float = 1.0) -> Rect:
    """The rectangle kept free of furniture on both sides of an open side."""
    horizontal, coord, a, b = portal
    if horizontal:
        return (a, coord - reach, b, coord + reach)
    return (coord - reach, a, coord + reach, b)


# Named settings. Sources of the figures: HouseExpo's 35,126 plans have 7.14 rooms on
# average; Explore-Bench's maps are 204-398 m²; MapEx explores KTH office floors of about
# 450-4,850 m²; office corridors are typically 1.5-2.4 m wide, cellular offices 10-20 m²,
# doors 0.8-1.2 m; open-plan offices plan about 8-13 m² per workstation (10 m² here);
# outer walls of masonry or concrete are 0.2-0.3 m, stud partitions about 0.1 m.
APARTMENT = BuildingConfig(
    name="apartment",
    floor_area=(150.0, 300.0),
    rooms=(6, 12),  # around HouseExpo's mean of 7, up to a large family flat
    bands=(1, 2),  # one corridor, or two wings joined by a cross corridor
    aspect=(0.8, 3.0),
    corridor_width=(1.2, 1.6),  # residential corridors
    room_depth=(3.4, 4.8),  # bedrooms of 10-20 m²
    room_width=(3.0, 4.6),
    end_rooms=(1.0, 0.0),  # the living room closes the corridors' west end
    end_width=(4.5, 7.0),
    end_open=0.5,
    open_areas=(0, 0),
    open_width=(6.0, 9.0),
    open_front=0.5,
    cross_corridors=(1, 2),
    suite=0.15,
    main_kind="bedroom",
    end_kind="living",
    room_mix=(("kitchen", 1, 0.1), ("bathroom", 1, 0.2), ("storage", 0, 0.1), ("study", 0, 0.1)),
    wall_thickness=(0.1, 0.12, 0.15),
)
OFFICE = BuildingConfig(
    name="office",
    floor_area=(400.0, 1500.0),  # the lower part of the KTH floors' range
    rooms=(8, 200),
    bands=(1, 3),  # long double-loaded corridors; two or three joined by cross corridors
    aspect=(1.3, 4.0),
    corridor_width=(1.5, 2.4),
    room_depth=(4.0, 5.0),  # with room_width: cellular offices of 10-20 m²
    room_width=(2.6, 4.2),
    end_rooms=(0.5, 0.3),  # open areas or meeting halls at corridor ends; else dead ends
    end_width=(5.0, 9.0),
    end_open=0.3,
    open_areas=(1, 3),  # a few open-plan areas
    open_width=(8.0, 16.0),
    open_front=0.5,
    cross_corridors=(1, 3),  # two or three make loops
    suite=0.1,
    main_kind="office",
    end_kind="open",
    room_mix=(
        ("meeting", 1, 0.08),
        ("kitchen", 1, 0.03),
        ("restroom", 2, 0.05),
        ("storage", 1, 0.05),
    ),
    wide_kind="meeting",
)
