"""Procedural indoor worlds made of the two primitives a ray caster can hit exactly.

The paper trains on AI2THOR living rooms and tests on HM3D; neither can be had here, so the
simulator builds its own: seeded, deterministic rooms of oriented boxes (yaw only, axis-aligned
in z) and vertical cylinders. What matters for ProxMaP is what a sensor 0.5 m above the floor
sees, so furniture is modelled where that differs: tables are a top on thin legs (a low laser
sees four dots, a camera sees the top only from above), sofas and cabinets stand on short legs
or toe kicks, wall shelves and wall-mounted TVs hang above the robot.

Two domains:

- ``living``: 30 single living rooms (ids 0-29; 0-19 train/validation, 20-29 test, as the
  paper splits AI2THOR's living rooms), rectangular or L-shaped, 4-9 m a side.
- ``apartment``: multi-room flats on a corridor (bedroom, kitchen, living room, office) with
  other furniture statistics and noisy sensors: the HM3D stand-in, test only.

Coordinates are world metres, z up, floor at z = 0, ceiling at ``CEILING_HEIGHT``.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

#: Bumped whenever a change alters any generated world; stored in dataset manifests.
#: 2: cluttered living rooms (more and smaller furniture, stools, floor clutter, partitions,
#: narrower walkways), so that targets carry as many occupied cells as AI2THOR's do.
#: The apartment domain is the same in both versions.
GENERATOR_VERSION = 2
#: every version ``make_world`` still builds, so a manifest of any of them regenerates bit for bit
SUPPORTED_VERSIONS = (1, 2)

CEILING_HEIGHT = 2.5
DOMAINS = ("living", "apartment")
LIVING_ROOMS = 30
APARTMENT_ROOMS = 6
#: ids usable per domain and split (the paper's split for living; apartment is test only)
LIVING_TRAINVAL_ROOMS = tuple(range(0, 20))
LIVING_TEST_ROOMS = tuple(range(20, 30))
#: held out of rooms 0-19 for validation (the paper trains and validates on its first 20 rooms)
LIVING_VAL_ROOMS = (18, 19)
LIVING_TRAIN_ROOMS = tuple(r for r in LIVING_TRAINVAL_ROOMS if r not in LIVING_VAL_ROOMS)
APARTMENT_TEST_ROOMS = tuple(range(APARTMENT_ROOMS))


class WorldError(ValueError):
    """An unknown domain, room id or split."""


def split_rooms(domain: str, split: str) -> tuple[int, ...]:
    """Room ids of a split; the split is by room so no test room is ever seen in training."""
    table = {
        ("living", "train"): LIVING_TRAIN_ROOMS,
        ("living", "val"): LIVING_VAL_ROOMS,
        ("living", "test"): LIVING_TEST_ROOMS,
        ("apartment", "test"): APARTMENT_TEST_ROOMS,
    }
    if (domain, split) not in table:
        if domain not in DOMAINS:
            raise WorldError(f"unknown domain {domain!r} (choose from {', '.join(DOMAINS)})")
        raise WorldError(f"domain {domain!r} has no {split!r} split (apartment is test only)")
    return table[(domain, split)]


def stable_seed(*parts) -> int:
    """A seed from names and numbers that is the same on every machine and Python run
    (``hash()`` of a str is salted per process, so it cannot be used)."""
    text = "/".join(str(p) for p in parts).encode()
    return int.from_bytes(hashlib.sha256(text).digest()[:8], "little")


@dataclass
class World:
    """A generated world: primitive arrays for the renderer plus what the data collection and
    the free-space map need (floor rectangles, labels)."""

    domain: str
    room_id: int
    seed: int
    #: (Nb, 7) float64: cx, cy, yaw, half_x, half_y, z0, z1
    boxes: np.ndarray
    box_kinds: list[str]
    #: (Nc, 5) float64: cx, cy, radius, z0, z1
    cylinders: np.ndarray
    cylinder_kinds: list[str]
    #: (R, 4) float64: x0, y0, x1, y1 -- the walkable floor is their union
    floor_rects: np.ndarray
    #: True for the apartment domain: the sensors add noise there
    noisy: bool = False
    ceiling: float = CEILING_HEIGHT
    furniture: list[str] = field(default_factory=list)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        r = self.floor_rects
        return (
            float(r[:, 0].min()),
            float(r[:, 1].min()),
            float(r[:, 2].max()),
            float(r[:, 3].max()),
        )

    def inside_floor(self, x, y) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)[..., None]
        y = np.asarray(y, dtype=np.float64)[..., None]
        r = self.floor_rects
        return ((x >= r[:, 0]) & (x <= r[:, 2]) & (y >= r[:, 1]) & (y <= r[:, 3])).any(axis=-1)

    def digest(self) -> str:
        """Hash of every number of the world, for determinism checks and manifests."""
        h = hashlib.sha256()
        for a in (self.boxes, self.cylinders, self.floor_rects):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        h.update("|".join(self.box_kinds + self.cylinder_kinds).encode())
        return h.hexdigest()[:16]


# --------------------------------------------------------------------------------------------
# building blocks


class _Builder:
    """Accumulates primitives; furniture is built in a local frame then placed."""

    def __init__(self) -> None:
        self.boxes: list[tuple] = []
        self.box_kinds: list[str] = []
        self.cyls: list[tuple] = []
        self.cyl_kinds: list[str] = []

    def box(self, cx, cy, yaw, hx, hy, z0, z1, kind):
        self.boxes.append((cx, cy, yaw, hx, hy, z0, z1))
        self.box_kinds.append(kind)

    def cyl(self, cx, cy, r, z0, z1, kind):
        self.cyls.append((cx, cy, r, z0, z1))
        self.cyl_kinds.append(kind)

    def place(self, piece: "_Piece", x: float, y: float, yaw: float) -> None:
        c, s = math.cos(yaw), math.sin(yaw)
        for (lx, ly, lyaw, hx, hy, z0, z1), kind in zip(piece.boxes, piece.box_kinds):
            self.box(
                x + c * lx - s * ly, y + s * lx + c * ly, _wrap(yaw + lyaw), hx, hy, z0, z1, kind
            )
        for (lx, ly, r, z0, z1), kind in zip(piece.cyls, piece.cyl_kinds):
            self.cyl(x + c * lx - s * ly, y + s * lx + c * ly, r, z0, z1, kind)


class _Piece(_Builder):
    """One piece of furniture in its own frame: footprint centred on the origin, half sizes
    (hx, hy), the front facing +y (towards the room when it stands against a wall)."""

    def __init__(self, name: str, hx: float, hy: float):
        super().__init__()
        self.name = name
        self.hx = hx
        self.hy = hy


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _legs(p: _Piece, hx, hy, inset, z1, thick, round_legs: bool, kind="leg"):
    for sx in (-1, 1):
        for sy in (-1, 1):
            x, y = sx * (hx - inset), sy * (hy - inset)
            if round_legs:
                p.cyl(x, y, thick / 2.0, 0.0, z1, kind)
            else:
                p.box(x, y, 0.0, thick / 2.0, thick / 2.0, 0.0, z1, kind)


def _table(rng, name, w, d, h, round_legs=None) -> _Piece:
    p = _Piece(name, w / 2, d / 2)
    top = rng.uniform(0.025, 0.05)
    p.box(0.0, 0.0, 0.0, w / 2, d / 2, h - top, h, "table_top")
    thick = rng.uniform(0.03, 0.06)
    _legs(
        p,
        w / 2,
        d / 2,
        rng.uniform(0.03, 0.12),
        h - top,
        thick,
        bool(rng.random() < 0.5) if round_legs is None else round_legs,
    )
    return p


def _chair(rng, name="chair") -> _Piece:
    w = rng.uniform(0.4, 0.5)
    p = _Piece(name, w / 2, w / 2)
    seat = rng.uniform(0.42, 0.48)
    p.box(0, 0, 0, w / 2, w / 2, seat - 0.04, seat, "chair_seat")
    p.box(0, -w / 2 + 0.02, 0, w / 2, 0.02, seat, seat + rng.uniform(0.35, 0.5), "chair_back")
    _legs(p, w / 2, w / 2, 0.03, seat - 0.04, rng.uniform(0.025, 0.04), bool(rng.random() < 0.5))
    return p


def _sofa(rng, l_shaped: bool, scale: float = 1.0) -> _Piece:
    w = rng.uniform(1.6, 2.4) * scale
    d = rng.uniform(0.8, 1.0)
    p = _Piece("sofa_l" if l_shaped else "sofa", w / 2, d / 2)
    legs = rng.random() < 0.5
    base = rng.uniform(0.08, 0.15) if legs else 0.0
    seat = rng.uniform(0.4, 0.48)
    back_t = rng.uniform(0.15, 0.25)
    arm_t = rng.uniform(0.1, 0.2)
    p.box(0, 0, 0, w / 2, d / 2, base, seat, "sofa_seat")
    p.box(0, -d / 2 + back_t / 2, 0, w / 2, back_t / 2, base, rng.uniform(0.75, 0.9), "sofa_back")
    for sx in (-1, 1):
        p.box(
            sx * (w / 2 - arm_t / 2),
            0,
            0,
            arm_t / 2,
            d / 2,
            base,
            rng.uniform(0.55, 0.65),
            "sofa_arm",
        )
    if legs:
        _legs(p, w / 2, d / 2, 0.05, base, 0.05, False)
    if l_shaped:
        ext = rng.uniform(0.7, 1.1)  # chaise reaching forward from one end
        side = 1 if rng.random() < 0.5 else -1
        cx = side * (w / 2 - d / 2)
        p.box(cx, d / 2 + ext / 2, 0, d / 2, ext / 2, base, seat, "sofa_seat")
        p.box(
            cx + side * (d / 2 - arm_t / 2),
            d / 2 + ext / 2,
            0,
            arm_t / 2,
            ext / 2,
            base,
            0.6,
            "sofa_arm",
        )
        # footprint grows forward; recentre so the footprint stays centred on the origin
        shift = ext / 2
        p.boxes = [(b[0], b[1] - shift) + b[2:] for b in p.boxes]
        p.cyls = [(c[0], c[1] - shift) + c[2:] for c in p.cyls]
        p.hy = (d + ext) / 2
    return p


def _armchair(rng) -> _Piece:
    w = rng.uniform(0.7, 0.95)
    d = rng.uniform(0.7, 0.9)
    p = _Piece("armchair", w / 2, d / 2)
    base = rng.uniform(0.1, 0.15) if rng.random() < 0.5 else 0.0
    p.box(0, 0, 0, w / 2, d / 2, base, 0.42, "chair_seat")
    p.box(0, -d / 2 + 0.09, 0, w / 2, 0.09, base, rng.uniform(0.75, 1.0), "chair_back")
    for sx in (-1, 1):
        p.box(sx * (w / 2 - 0.07), 0, 0, 0.07, d / 2, base, 0.6, "chair_arm")
    if base:
        _legs(p, w / 2, d / 2, 0.04, base, 0.04, True)
    return p


def _solid(name, kind, w, d, z0, z1) -> _Piece:
    p = _Piece(name, w / 2, d / 2)
    p.box(0, 0, 0, w / 2, d / 2, z0, z1, kind)
    return p


def _cabinet(rng, name="cabinet", w=None, d=None, h=None) -> _Piece:
    """A sideboard/cabinet on short legs or a toe kick: a gap a low laser looks under."""
    w = rng.uniform(0.8, 1.6) if w is None else w
    d = rng.uniform(0.4, 0.5) if d is None else d
    h = rng.uniform(0.75, 1.0) if h is None else h
    p = _Piece(name, w / 2, d / 2)
    style = rng.integers(3)
    if style == 0:  # on legs
        gap = rng.uniform(0.1, 0.2)
        p.box(0, 0, 0, w / 2, d / 2, gap, h, name)
        _legs(p, w / 2, d / 2, 0.04, gap, 0.04, bool(rng.random() < 0.5))
    elif style == 1:  # recessed toe kick
        kick = rng.uniform(0.08, 0.12)
        p.box(0, -0.05, 0, w / 2 - 0.03, d / 2 - 0.05, 0.0, kick, "toe_kick")
        p.box(0, 0, 0, w / 2, d / 2, kick, h, name)
    else:
        p.box(0, 0, 0, w / 2, d / 2, 0.0, h, name)
    return p


def _tv_stand(rng) -> _Piece:
    w = rng.uniform(1.2, 1.8)
    d = rng.uniform(0.4, 0.5)
    h = rng.uniform(0.4, 0.6)
    p = _cabinet(rng, "tv_stand", w, d, h)
    tw = min(w - 0.1, rng.uniform(1.0, 1.5))
    p.box(0, -d / 2 + 0.1, 0, tw / 2, 0.03, h, h + tw * 0.58, "tv")
    return p


def _shelf(rng, tall=True) -> _Piece:
    w = rng.uniform(0.8, 1.6)
    d = rng.uniform(0.3, 0.4)
    h = rng.uniform(1.7, 2.1) if tall else rng.uniform(0.8, 1.2)
    p = _Piece("shelf", w / 2, d / 2)
    # open shelving: side panels and boards, a back panel; a low sensor sees into it
    p.box(0, -d / 2 + 0.01, 0, w / 2, 0.01, 0.0, h, "shelf_back")
    for sx in (-1, 1):
        p.box(sx * (w / 2 - 0.015), 0, 0, 0.015, d / 2, 0.0, h, "shelf_side")
    n = int(h / 0.38) + 1
    for k in range(n):
        z = 0.05 + k * (h - 0.07) / max(n - 1, 1)
        p.box(0, 0, 0, w / 2, d / 2, z, z + 0.02, "shelf_board")
    return p


def _wall_shelf(rng) -> _Piece:
    """Hangs above the robot: the overhang case (above max_obstacle_height, so not an obstacle)."""
    w = rng.uniform(0.6, 1.4)
    d = rng.uniform(0.2, 0.3)
    z = rng.uniform(1.2, 1.7)
    return _solid("wall_shelf", "wall_shelf", w, d, z, z + rng.uniform(0.03, 0.3))


def _plant(rng) -> _Piece:
    pot_r = rng.uniform(0.12, 0.22)
    p = _Piece("plant", pot_r + 0.15, pot_r + 0.15)
    pot_h = rng.uniform(0.25, 0.5)
    p.cyl(0, 0, pot_r, 0.0, pot_h, "plant_pot")
    p.cyl(
        0, 0, pot_r + rng.uniform(0.05, 0.15), pot_h, pot_h + rng.uniform(0.4, 1.0), "plant_leaves"
    )
    p.hx = p.hy = pot_r + 0.15
    return p


def _floor_lamp(rng) -> _Piece:
    p = _Piece("floor_lamp", 0.18, 0.18)
    h = rng.uniform(1.4, 1.8)
    p.cyl(0, 0, rng.uniform(0.12, 0.18), 0.0, 0.03, "lamp_base")
    p.cyl(0, 0, rng.uniform(0.012, 0.02), 0.03, h, "lamp_pole")
    p.cyl(0, 0, rng.uniform(0.15, 0.25), h, h + 0.25, "lamp_shade")
    return p


def _low_item(rng) -> _Piece:
    kind = int(rng.integers(3))
    if kind == 0:
        r = rng.uniform(0.2, 0.3)
        p = _Piece("ottoman", r, r)
        p.cyl(0, 0, r, 0.0, rng.uniform(0.3, 0.45), "ottoman")
        return p
    if kind == 1:
        return _solid(
            "box", "box", rng.uniform(0.3, 0.6), rng.uniform(0.3, 0.5), 0.0, rng.uniform(0.1, 0.35)
        )
    return _table(
        rng, "side_table", rng.uniform(0.4, 0.55), rng.uniform(0.4, 0.55), rng.uniform(0.45, 0.6)
    )


def _dining_set(rng, w=None, d=None, chairs=True) -> _Piece:
    w = rng.uniform(1.2, 1.8) if w is None else w
    d = rng.uniform(0.75, 0.95) if d is None else d
    table = _table(rng, "dining_table", w, d, rng.uniform(0.72, 0.77))
    margin = 0.45 if chairs else 0.0
    p = _Piece("dining_set", w / 2 + (0.0 if not chairs else 0.1), d / 2 + margin)
    p.boxes, p.box_kinds = list(table.boxes), list(table.box_kinds)
    p.cyls, p.cyl_kinds = list(table.cyls), list(table.cyl_kinds)
    if chairs:
        per_side = max(1, int(w / 0.6))
        for side in (-1, 1):
            for k in range(per_side):
                if rng.random() < 0.2:
                    continue  # a chair pulled away
                x = -w / 2 + (k + 0.5) * w / per_side + rng.uniform(-0.05, 0.05)
                y = side * (d / 2 + rng.uniform(0.05, 0.25))
                ch = _chair(rng)
                sub = _Builder()
                sub.place(ch, x, y, 0.0 if side < 0 else math.pi)
                p.boxes += sub.boxes
                p.box_kinds += sub.box_kinds
                p.cyls += sub.cyls
                p.cyl_kinds += sub.cyl_kinds
    return p


def _bed(rng) -> _Piece:
    w = rng.choice([0.9, 1.4, 1.6, 1.8]) + rng.uniform(-0.05, 0.05)
    d = rng.uniform(1.95, 2.15)
    p = _Piece("bed", w / 2, d / 2)
    gap = rng.uniform(0.15, 0.3) if rng.random() < 0.5 else 0.0
    p.box(0, 0, 0, w / 2, d / 2, gap, rng.uniform(0.45, 0.6), "bed")
    p.box(0, -d / 2 + 0.04, 0, w / 2, 0.04, 0.0, rng.uniform(0.9, 1.2), "headboard")
    if gap:
        _legs(p, w / 2, d / 2, 0.05, gap, 0.06, False)
    return p


def _desk(rng) -> _Piece:
    w = rng.uniform(1.0, 1.6)
    d = rng.uniform(0.55, 0.75)
    p = _Piece("desk", w / 2, d / 2 + 0.35)
    h = rng.uniform(0.72, 0.76)
    p.box(0, -0.35 / 2 - 0.0, 0, w / 2, d / 2, h - 0.03, h, "desk_top")
    for sx in (-1, 1):  # panel legs: a desk seen from below is two slabs
        p.box(sx * (w / 2 - 0.02), -0.175, 0, 0.02, d / 2 - 0.02, 0.0, h - 0.03, "desk_side")
    # office chair: five-star base, pole and seat
    cy = d / 2 - 0.05
    p.cyl(0, cy, 0.3, 0.0, 0.08, "chair_base")
    p.cyl(0, cy, 0.03, 0.08, 0.45, "chair_pole")
    p.box(0, cy, 0, 0.24, 0.24, 0.45, 0.52, "chair_seat")
    p.box(0, cy + 0.22, 0, 0.22, 0.03, 0.52, 1.0, "chair_back")
    return p


def _counter(rng, w) -> _Piece:
    d = rng.uniform(0.58, 0.65)
    p = _Piece("counter", w / 2, d / 2)
    p.box(0, -0.04, 0, w / 2, d / 2 - 0.04, 0.0, 0.1, "toe_kick")
    p.box(0, 0, 0, w / 2, d / 2, 0.1, rng.uniform(0.88, 0.92), "counter")
    p.box(0, -d / 2 + 0.17, 0, w / 2, 0.17, 1.45, 2.1, "wall_cabinet")
    return p


# --------------------------------------------------------------------------------------------
# rooms


@dataclass
class _Space:
    """A room or corridor: floor rectangles and wall edges (p0 -> p1, interior on the left)."""

    kind: str
    rects: list[tuple[float, float, float, float]]
    edges: list[tuple[tuple[float, float], tuple[float, float]]]
    doors: list[tuple[float, float, float, float]] = field(default_factory=list)  # keep-out rects


def _rect_edges(x0, y0, x1, y1):
    return [((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))]


def _obb_corners(cx, cy, yaw, hx, hy) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return local @ np.array([[c, s], [-s, c]]) + (cx, cy)


def _obb_overlap(a, b, margin: float) -> bool:
    """Separating-axis test of two oriented rectangles (cx, cy, yaw, hx, hy), ``a`` grown by
    ``margin`` on every side."""
    ca = _obb_corners(a[0], a[1], a[2], a[3] + margin, a[4] + margin)
    cb = _obb_corners(*b)
    for yaw in (a[2], b[2]):
        for ax in ((math.cos(yaw), math.sin(yaw)), (-math.sin(yaw), math.cos(yaw))):
            pa = ca @ ax
            pb = cb @ ax
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


class _Room:
    """Furniture placement in one space: against walls or in the open, with walkways kept."""

    def __init__(self, rng, space: _Space, builder: _Builder, walkway: float):
        self.rng = rng
        self.space = space
        self.b = builder
        self.walkway = walkway
        self.footprints: list[tuple] = []
        self.names: list[str] = []
        rects = np.array(space.rects)
        self._rects = rects

    def _inside(self, pts: np.ndarray, margin: float) -> bool:
        r = self._rects
        x = pts[:, 0:1]
        y = pts[:, 1:2]
        ok = (
            (x >= r[:, 0] + margin - 1e-9)
            & (x <= r[:, 2] - margin + 1e-9)
            & (y >= r[:, 1] + margin - 1e-9)
            & (y <= r[:, 3] - margin + 1e-9)
        ).any(axis=1)
        return bool(ok.all())

    def _fits(self, fp, wall_margin: float, walkway: float, ignore: int | None = None) -> bool:
        cx, cy, yaw, hx, hy = fp
        corners = _obb_corners(*fp)
        mids = (corners + np.roll(corners, 1, axis=0)) / 2.0
        pts = np.vstack([corners, mids, [[cx, cy]]])
        if not self._inside(pts, wall_margin):
            return False
        for k, other in enumerate(self.footprints):
            if k == ignore:
                continue
            if _obb_overlap(fp, other, walkway):
                return False
        for d in self.space.doors:
            door = (
                (d[0] + d[2]) / 2,
                (d[1] + d[3]) / 2,
                0.0,
                (d[2] - d[0]) / 2,
                (d[3] - d[1]) / 2,
            )
            if _obb_overlap(fp, door, 0.05):
                return False
        return True

    def _commit(self, piece: _Piece, fp) -> int:
        self.b.place(piece, fp[0], fp[1], fp[2])
        self.footprints.append(fp)
        self.names.append(piece.name)
        return len(self.footprints) - 1

    def against_wall(
        self,
        piece: _Piece,
        tries: int = 40,
        gap: tuple[float, float] = (0.0, 0.05),
        walkway: float | None = None,
    ):
        """Back to a wall, front (+y of the piece) facing into the room."""
        walkway = self.walkway if walkway is None else walkway
        edges = self.space.edges
        lengths = np.array([math.dist(p0, p1) for p0, p1 in edges])
        ok = lengths > 2 * piece.hx + 0.1
        if not ok.any():
            return None
        prob = np.where(ok, lengths, 0.0)
        prob = prob / prob.sum()
        for _ in range(tries):
            e = int(self.rng.choice(len(edges), p=prob))
            (x0, y0), (x1, y1) = edges[e]
            L = lengths[e]
            ux, uy = (x1 - x0) / L, (y1 - y0) / L
            nx, ny = -uy, ux  # interior on the left
            t = self.rng.uniform(piece.hx + 0.02, L - piece.hx - 0.02)
            off = piece.hy + self.rng.uniform(*gap) + 1e-3
            cx, cy = x0 + ux * t + nx * off, y0 + uy * t + ny * off
            yaw = math.atan2(ny, nx) - math.pi / 2  # piece +y along the inward normal
            fp = (cx, cy, _wrap(yaw), piece.hx, piece.hy)
            if self._fits(fp, 0.0, walkway):
                return self._commit(piece, fp)
        return None

    def in_corner(self, piece: _Piece, tries: int = 20):
        for _ in range(tries):
            r = self.space.rects[int(self.rng.integers(len(self.space.rects)))]
            sx = self.rng.integers(2)
            sy = self.rng.integers(2)
            m = piece.hx + 0.03
            cx = r[0] + m if sx == 0 else r[2] - m
            cy = r[1] + m if sy == 0 else r[3] - m
            fp = (cx, cy, 0.0, piece.hx, piece.hy)
            if self._fits(fp, 0.0, min(self.walkway, 0.4)):
                return self._commit(piece, fp)
        return self.against_wall(piece, tries)

    def in_open(
        self,
        piece: _Piece,
        tries: int = 40,
        wall_margin: float | None = None,
        walkway: float | None = None,
    ):
        """Anywhere on the floor, ``wall_margin`` from the walls and ``walkway`` (default: the
        room's) from other pieces; clutter passes a smaller walkway than furniture."""
        wall_margin = self.walkway if wall_margin is None else wall_margin
        walkway = self.walkway if walkway is None else walkway
        for _ in range(tries):
            r = self.space.rects[int(self.rng.integers(len(self.space.rects)))]
            lo_x, hi_x = r[0] + wall_margin, r[2] - wall_margin
            lo_y, hi_y = r[1] + wall_margin, r[3] - wall_margin
            if hi_x <= lo_x or hi_y <= lo_y:
                continue
            cx = self.rng.uniform(lo_x, hi_x)
            cy = self.rng.uniform(lo_y, hi_y)
            yaw = self.rng.integers(4) * math.pi / 2
            if self.rng.random() < 0.3:
                yaw += self.rng.uniform(-0.6, 0.6)
            fp = (cx, cy, _wrap(yaw), piece.hx, piece.hy)
            if self._fits(fp, wall_margin, walkway):
                return self._commit(piece, fp)
        return None

    def in_front_of(
        self, parent: int, piece: _Piece, distance: tuple[float, float], tries: int = 10
    ):
        """A coffee table in front of a sofa: closer than the walkway rule allows elsewhere."""
        px, py, pyaw, phx, phy = self.footprints[parent]
        for _ in range(tries):
            d = phy + piece.hy + self.rng.uniform(*distance)
            along = self.rng.uniform(-0.2, 0.2) * phx
            fx, fy = -math.sin(pyaw), math.cos(pyaw)  # parent's +y in the world
            cx = px + fx * d + math.cos(pyaw) * along
            cy = py + fy * d + math.sin(pyaw) * along
            fp = (cx, cy, pyaw, piece.hx, piece.hy)
            if not self._fits(fp, 0.3, 0.0, ignore=None):
                continue
            others_ok = all(
                not _obb_overlap(fp, o, self.walkway)
                for k, o in enumerate(self.footprints)
                if k != parent
            ) and not _obb_overlap(fp, self.footprints[parent], 0.25)
            if others_ok:
                return self._commit(piece, fp)
        return None


def _walls(
    builder: _Builder, space: _Space, door_gaps: list[tuple], thickness: float, height: float
):
    """Wall boxes just outside every edge, with the door gaps left open."""
    for (x0, y0), (x1, y1) in space.edges:
        L = math.dist((x0, y0), (x1, y1))
        ux, uy = (x1 - x0) / L, (y1 - y0) / L
        nx, ny = -uy, ux
        cuts = []
        for gx0, gy0, gx1, gy1 in door_gaps:
            # a gap rectangle on this edge: project onto the edge, must lie within the wall band
            cxg, cyg = (gx0 + gx1) / 2, (gy0 + gy1) / 2
            dist_n = (cxg - x0) * nx + (cyg - y0) * ny
            if -thickness * 1.5 - 1e-6 <= dist_n <= 1e-6 + 0.5 * thickness:
                ta = (gx0 - x0) * ux + (gy0 - y0) * uy
                tb = (gx1 - x0) * ux + (gy1 - y0) * uy
                lo, hi = min(ta, tb), max(ta, tb)
                if min(hi, L) - max(lo, 0.0) > 0.05:
                    cuts.append((max(lo, 0.0), min(hi, L)))
        cuts.sort()
        pieces = []
        start = -thickness
        for lo, hi in cuts:
            if lo > start:
                pieces.append((start, lo))
            start = max(start, hi)
        if start < L + thickness:
            pieces.append((start, L + thickness))
        for a, b in pieces:
            if b - a < 1e-3:
                continue
            t = (a + b) / 2
            cx = x0 + ux * t - nx * thickness / 2
            cy = y0 + uy * t - ny * thickness / 2
            builder.box(
                cx, cy, math.atan2(uy, ux), (b - a) / 2, thickness / 2, 0.0, height, "wall"
            )


def _door_lintels(builder: _Builder, gaps, height: float):
    """Door openings are 2.05 m high: a lintel box above each gap, above every sensor's care."""
    for gx0, gy0, gx1, gy1 in gaps:
        builder.box(
            (gx0 + gx1) / 2,
            (gy0 + gy1) / 2,
            0.0,
            (gx1 - gx0) / 2,
            (gy1 - gy0) / 2,
            2.05,
            height,
            "lintel",
        )


def _shell(builder: _Builder, bounds, margin: float, height: float):
    """Outer walls beyond the doors (a hallway), so rays through a door end on something."""
    x0, y0, x1, y1 = bounds
    sp = _Space(
        "shell",
        [(x0 - margin, y0 - margin, x1 + margin, y1 + margin)],
        _rect_edges(x0 - margin, y0 - margin, x1 + margin, y1 + margin),
    )
    _walls(builder, sp, [], 0.2, height)


def _living_space(rng) -> tuple[_Space, list[tuple]]:
    W = rng.uniform(4.0, 8.5)
    D = rng.uniform(4.0, 7.5)
    if rng.random() < 0.35 and min(W, D) > 5.0:
        a = rng.uniform(0.3, 0.5) * W
        b = rng.uniform(0.3, 0.5) * D
        verts = [(0, 0), (W, 0), (W, D - b), (W - a, D - b), (W - a, D), (0, D)]
        rects = [(0.0, 0.0, W, D - b), (0.0, D - b, W - a, D)]
        kind = "living_l"
    else:
        verts = [(0, 0), (W, 0), (W, D), (0, D)]
        rects = [(0.0, 0.0, W, D)]
        kind = "living"
    edges = [(verts[k], verts[(k + 1) % len(verts)]) for k in range(len(verts))]
    # doors on one or two edges, away from the corners
    gaps = []
    keep = []
    n_doors = 1 + int(rng.random() < 0.5)
    lengths = np.array([math.dist(p0, p1) for p0, p1 in edges])
    for e in rng.choice(len(edges), size=n_doors, replace=False, p=lengths / lengths.sum()):
        (x0, y0), (x1, y1) = edges[int(e)]
        L = float(lengths[int(e)])
        w = rng.uniform(0.8, 1.2)
        if L < w + 0.6:
            continue
        t = rng.uniform(0.3, L - w - 0.3)
        ux, uy = (x1 - x0) / L, (y1 - y0) / L
        nx, ny = -uy, ux
        ax, ay = x0 + ux * t, y0 + uy * t
        bx, by = ax + ux * w, ay + uy * w
        # gap rectangle spanning the wall band (outside the edge)
        pts = np.array(
            [
                [ax, ay],
                [bx, by],
                [ax - nx * 0.15, ay - ny * 0.15],
                [bx - nx * 0.15, by - ny * 0.15],
            ]
        )
        gaps.append((pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()))
        kp = np.array(
            [[ax, ay], [bx, by], [ax + nx * 0.9, ay + ny * 0.9], [bx + nx * 0.9, by + ny * 0.9]]
        )
        keep.append((kp[:, 0].min(), kp[:, 1].min(), kp[:, 0].max(), kp[:, 1].max()))
    return _Space(kind, rects, edges, keep), gaps


def _furnish_living(rng, room: _Room, area: float, stats: str = "living"):
    """The living-room mix: a sofa group, TV, storage, tables, plants, lamps, clutter."""
    big = area > 30
    sofa = room.against_wall(_sofa(rng, l_shaped=bool(rng.random() < 0.3)), gap=(0.02, 0.1))
    if sofa is not None and rng.random() < 0.85:
        w = rng.uniform(0.8, 1.3)
        room.in_front_of(
            sofa,
            _table(rng, "coffee_table", w, rng.uniform(0.5, 0.7), rng.uniform(0.38, 0.46)),
            (0.3, 0.5),
        )
    if rng.random() < 0.85:
        room.against_wall(_tv_stand(rng))
    if big and rng.random() < 0.6 or rng.random() < 0.25:
        room.in_open(_dining_set(rng))
    for _ in range(int(rng.integers(1, 4))):
        room.against_wall(_armchair(rng)) if rng.random() < 0.4 else room.in_open(_armchair(rng))
    for _ in range(int(rng.integers(1, 4))):
        room.against_wall(_shelf(rng, tall=bool(rng.random() < 0.7)))
    for _ in range(int(rng.integers(0, 3 + big))):
        room.against_wall(_cabinet(rng, "sideboard"))
    for _ in range(int(rng.integers(1, 5))):
        room.in_corner(_plant(rng))
    for _ in range(int(rng.integers(0, 3))):
        room.in_corner(_floor_lamp(rng))
    for _ in range(int(rng.integers(1, 5))):
        room.in_open(_low_item(rng), wall_margin=0.3)
    for _ in range(int(rng.integers(0, 3))):
        room.against_wall(_wall_shelf(rng))
    for _ in range(int(rng.integers(0, 3))):
        room.in_open(
            _table(
                rng,
                "side_table",
                rng.uniform(0.4, 0.6),
                rng.uniform(0.4, 0.6),
                rng.uniform(0.5, 0.65),
            ),
            wall_margin=0.3,
        )


def _furnish_apartment_room(rng, room: _Room, kind: str, area: float):
    """Other statistics than the living domain: bedrooms, kitchens, offices, fuller rooms."""
    if kind == "bedroom":
        room.against_wall(_bed(rng), gap=(0.0, 0.02))
        for _ in range(int(rng.integers(0, 3))):
            room.against_wall(
                _cabinet(rng, "nightstand", rng.uniform(0.4, 0.5), 0.4, rng.uniform(0.5, 0.6))
            )
        room.against_wall(
            _solid(
                "wardrobe",
                "wardrobe",
                rng.uniform(1.0, 2.0),
                rng.uniform(0.55, 0.62),
                0.0,
                rng.uniform(1.9, 2.3),
            )
        )
        if rng.random() < 0.5:
            room.against_wall(_desk(rng))
    elif kind == "kitchen":
        for _ in range(int(rng.integers(1, 3))):
            room.against_wall(_counter(rng, rng.uniform(1.5, 3.0)), gap=(0.0, 0.01))
        room.against_wall(
            _solid(
                "fridge",
                "fridge",
                rng.uniform(0.6, 0.75),
                rng.uniform(0.6, 0.7),
                0.0,
                rng.uniform(1.7, 2.0),
            )
        )
        if rng.random() < 0.7:
            room.in_open(_dining_set(rng, w=rng.uniform(0.8, 1.4), d=rng.uniform(0.7, 0.9)))
        else:
            room.in_open(
                _table(
                    rng,
                    "kitchen_island",
                    rng.uniform(1.2, 2.0),
                    rng.uniform(0.6, 0.9),
                    0.9,
                    round_legs=False,
                )
            )
    elif kind == "office":
        for _ in range(int(rng.integers(1, 3))):
            room.against_wall(_desk(rng))
        for _ in range(int(rng.integers(1, 3))):
            room.against_wall(_shelf(rng))
        room.against_wall(_cabinet(rng, "filing_cabinet", 0.45, 0.6, rng.uniform(0.7, 1.3)))
    else:  # living, but a smaller mix with more small items
        _furnish_living(rng, room, area * 0.8)
        for _ in range(int(rng.integers(1, 4))):
            room.in_open(_low_item(rng), wall_margin=0.3)
    for _ in range(int(rng.integers(0, 3))):
        room.in_corner(_plant(rng))
    for _ in range(int(rng.integers(0, 3))):
        room.against_wall(_low_item(rng))


def _stool(rng) -> _Piece:
    """A bar or foot stool: a small seat on three or four thin legs (a low sensor sees dots)."""
    r = rng.uniform(0.15, 0.22)
    p = _Piece("stool", r, r)
    h = rng.uniform(0.4, 0.75)
    p.cyl(0, 0, r, h - 0.04, h, "stool_seat")
    n = 3 + int(rng.random() < 0.5)
    thick = rng.uniform(0.015, 0.03)
    for k in range(n):
        a = 2 * math.pi * k / n
        p.cyl(0.75 * r * math.cos(a), 0.75 * r * math.sin(a), thick, 0.0, h - 0.04, "leg")
    return p


def _clutter(rng) -> _Piece:
    """Floor clutter a robot has to go around: boxes, baskets, toys, shoes, bags, cushions."""
    kind = int(rng.integers(6))
    if kind == 0:  # a storage / moving box
        return _solid(
            "box",
            "box",
            rng.uniform(0.25, 0.6),
            rng.uniform(0.25, 0.5),
            0.0,
            rng.uniform(0.2, 0.45),
        )
    if kind == 1:  # a basket or bin
        r = rng.uniform(0.15, 0.25)
        p = _Piece("basket", r, r)
        p.cyl(0, 0, r, 0.0, rng.uniform(0.25, 0.5), "basket")
        return p
    if kind == 2:  # a pile of toys / small things
        p = _Piece("toys", 0.3, 0.3)
        for _ in range(int(rng.integers(3, 7))):
            x, y = rng.uniform(-0.22, 0.22, size=2)
            if rng.random() < 0.5:
                p.cyl(x, y, rng.uniform(0.04, 0.09), 0.0, rng.uniform(0.05, 0.3), "toy")
            else:
                p.box(
                    x,
                    y,
                    rng.uniform(-math.pi, math.pi),
                    rng.uniform(0.03, 0.08),
                    rng.uniform(0.03, 0.08),
                    0.0,
                    rng.uniform(0.05, 0.25),
                    "toy",
                )
        return p
    if kind == 3:  # shoes / a bag
        p = _Piece("shoes", 0.2, 0.2)
        for sx in (-1, 1):
            p.box(
                sx * 0.06,
                rng.uniform(-0.05, 0.05),
                rng.uniform(-0.3, 0.3),
                0.045,
                0.13,
                0.0,
                rng.uniform(0.08, 0.14),
                "shoe",
            )
        return p
    if kind == 4:  # a floor cushion / pouffe
        r = rng.uniform(0.25, 0.35)
        p = _Piece("pouffe", r, r)
        p.cyl(0, 0, r, 0.0, rng.uniform(0.15, 0.4), "pouffe")
        return p
    # a stack of two boxes
    w, d = rng.uniform(0.3, 0.5), rng.uniform(0.3, 0.45)
    p = _solid("box_stack", "box", w, d, 0.0, rng.uniform(0.25, 0.4))
    top = float(p.boxes[0][6])
    p.box(
        rng.uniform(-0.05, 0.05),
        rng.uniform(-0.05, 0.05),
        rng.uniform(-0.3, 0.3),
        w * 0.4,
        d * 0.4,
        top,
        top + rng.uniform(0.2, 0.35),
        "box",
    )
    return p


def _partition(rng) -> _Piece:
    """A partial wall, half wall or room divider standing out from a wall into the room: the
    piece's depth (+y, into the room) is the partition's length."""
    length = rng.uniform(0.8, 2.2)
    t = rng.uniform(0.08, 0.15)
    h = CEILING_HEIGHT if rng.random() < 0.6 else rng.uniform(0.9, 1.3)
    p = _Piece("partition", t / 2, length / 2)
    p.box(0, 0, 0, t / 2, length / 2, 0.0, h, "partial_wall")
    return p


def _bench(rng) -> _Piece:
    w = rng.uniform(0.8, 1.5)
    d = rng.uniform(0.3, 0.45)
    if rng.random() < 0.5:
        return _table(rng, "bench", w, d, rng.uniform(0.4, 0.48))
    return _solid("bench", "bench", w, d, 0.0, rng.uniform(0.4, 0.48))


def _furnish_living_v2(rng, room: _Room, area: float):
    """Version 2's living room: the v1 mix plus partial walls, loose chairs and stools, more
    plants, benches, boxes and floor clutter. Furniture keeps the room's walkway; clutter may
    stand close to walls and furniture (``tight``), as it does in lived-in rooms, and loose
    chairs and stools keep a ``narrow`` gap (0.42-0.55 m, still passable by the 0.2 m-radius
    robot), so passages get narrow. Counts grow with the floor area (20 m^2 is typical)."""
    per = max(area / 20.0, 0.6)
    for _ in range(int(rng.integers(0, 3))):
        room.against_wall(_partition(rng), gap=(0.0, 0.01), walkway=0.6)
    _furnish_living(rng, room, area)
    narrow = float(rng.uniform(0.42, 0.55))
    tight = float(rng.uniform(0.08, 0.2))
    for _ in range(int(round(per * rng.uniform(1, 4)))):
        room.in_open(_chair(rng), wall_margin=0.3, walkway=narrow)
    for _ in range(int(round(per * rng.uniform(1, 4)))):
        room.in_open(_stool(rng), wall_margin=0.3, walkway=narrow)
    for _ in range(int(round(per * rng.uniform(1, 4)))):
        room.against_wall(_plant(rng), walkway=tight) if rng.random() < 0.6 else room.in_open(
            _plant(rng), wall_margin=0.1, walkway=narrow
        )
    for _ in range(int(round(per * rng.uniform(1, 3)))):
        room.against_wall(_bench(rng), walkway=tight)
    for _ in range(int(round(per * rng.uniform(1, 3)))):  # low open shelves, toy racks
        room.against_wall(_shelf(rng, tall=False), walkway=tight)
    for _ in range(int(round(per * rng.uniform(2, 5)))):  # small tables: tops seen from below
        room.in_open(
            _table(
                rng,
                "side_table",
                rng.uniform(0.4, 0.8),
                rng.uniform(0.4, 0.6),
                rng.uniform(0.5, 0.75),
            ),
            wall_margin=0.1,
            walkway=narrow,
        )
    for _ in range(int(round(per * rng.uniform(3, 8)))):
        room.against_wall(_clutter(rng), walkway=tight, gap=(0.0, 0.3))
    for _ in range(int(round(per * rng.uniform(6, 14)))):
        room.in_open(
            _clutter(rng), wall_margin=0.1, walkway=tight if rng.random() < 0.5 else narrow
        )


def _build_living(rng, room_id: int, version: int = GENERATOR_VERSION) -> World:
    b = _Builder()
    space, gaps = _living_space(rng)
    _walls(b, space, gaps, 0.15, CEILING_HEIGHT)
    _door_lintels(b, gaps, CEILING_HEIGHT)
    rects = np.array(space.rects)
    bounds = (rects[:, 0].min(), rects[:, 1].min(), rects[:, 2].max(), rects[:, 3].max())
    _shell(b, bounds, 1.6, CEILING_HEIGHT)
    area = float(((rects[:, 2] - rects[:, 0]) * (rects[:, 3] - rects[:, 1])).sum())
    room = _Room(
        rng,
        space,
        b,
        walkway=float(rng.uniform(0.5, 0.7) if version < 2 else rng.uniform(0.45, 0.6)),
    )
    if version >= 2:
        _furnish_living_v2(rng, room, area)
    else:
        _furnish_living(rng, room, area)
    return _finish(b, "living", room_id, rects, False, room.names, version)


def _build_apartment(rng, room_id: int) -> World:
    """A corridor along x with rooms on both sides; doors from the corridor into every room."""
    b = _Builder()
    t = 0.12  # interior walls, centred on the layout lines
    corridor_w = rng.uniform(1.1, 1.6)
    n_low = int(rng.integers(2, 4))
    n_high = int(rng.integers(2, 4))
    low_d = rng.uniform(3.0, 4.5)
    high_d = rng.uniform(3.0, 4.5)

    def widths(n):
        return rng.uniform(2.8, 4.8, size=n)

    wl, wh = widths(n_low), widths(n_high)
    L = float(max(wl.sum(), wh.sum()))
    wl *= L / wl.sum()
    wh *= L / wh.sum()
    yc0, yc1 = low_d, low_d + corridor_w
    ytop = yc1 + high_d
    kinds_pool = ["bedroom", "kitchen", "living", "office", "bedroom", "living"]
    rng.shuffle(kinds_pool)
    spaces: list[_Space] = []
    floor_rects = []
    door_gaps = []
    h = t / 2
    corridor = _Space(
        "corridor", [(h, yc0 + h, L - h, yc1 - h)], _rect_edges(h, yc0 + h, L - h, yc1 - h)
    )
    k = 0
    for side, ws, (ya, yb) in (("low", wl, (0.0, yc0)), ("high", wh, (yc1, ytop))):
        x = 0.0
        for w in ws:
            rect = (x + h, ya + h, x + w - h, yb - h)
            kind = kinds_pool[k % len(kinds_pool)]
            k += 1
            sp = _Space(kind, [rect], _rect_edges(*rect))
            dw = rng.uniform(0.8, 1.0)
            dx = rng.uniform(x + 0.4, x + w - 0.4 - dw)
            yline = yc0 if side == "low" else yc1
            gap = (dx, yline - h - 1e-3, dx + dw, yline + h + 1e-3)
            door_gaps.append(gap)
            keep_y = (yline - 0.9, yline) if side == "low" else (yline, yline + 0.9)
            sp.doors.append((dx, keep_y[0], dx + dw, keep_y[1]))
            corridor.doors.append((dx - 0.1, yc0, dx + dw + 0.1, yc1))
            spaces.append(sp)
            floor_rects.append(rect)
            x += w
    # the flat's entrance at one end of the corridor
    end_gap = (-h - 1e-3, yc0 + h + 0.1, h + 1e-3, yc1 - h - 0.1)
    door_gaps.append(end_gap)
    spaces.append(corridor)
    floor_rects.append(corridor.rects[0])
    for sp in spaces:
        _walls(b, sp, door_gaps, h, CEILING_HEIGHT)
    _door_lintels(b, door_gaps[:-1], CEILING_HEIGHT)
    # door openings are floor too, so the free-space map connects the rooms
    floor_rects += [g for g in door_gaps[:-1]]
    bounds = (0.0, 0.0, L, ytop)
    _shell(b, bounds, 1.6, CEILING_HEIGHT)
    names = []
    for sp in spaces:
        r = sp.rects[0]
        area = (r[2] - r[0]) * (r[3] - r[1])
        room = _Room(rng, sp, b, walkway=float(rng.uniform(0.5, 0.7)))
        if sp.kind == "corridor":
            for _ in range(int(rng.integers(0, 3))):
                room.in_corner(_plant(rng)) if rng.random() < 0.5 else room.against_wall(
                    _cabinet(
                        rng, "shoe_cabinet", rng.uniform(0.6, 1.0), 0.3, rng.uniform(0.5, 1.0)
                    )
                )
        else:
            _furnish_apartment_room(rng, room, sp.kind, area)
        names += room.names
    return _finish(b, "apartment", room_id, np.array(floor_rects), True, names, 1)


def _finish(b: _Builder, domain, room_id, rects, noisy, names, version) -> World:
    return World(
        domain=domain,
        room_id=room_id,
        seed=stable_seed(domain, room_id, version),
        boxes=np.array(b.boxes, dtype=np.float64).reshape(-1, 7),
        box_kinds=list(b.box_kinds),
        cylinders=np.array(b.cyls, dtype=np.float64).reshape(-1, 5),
        cylinder_kinds=list(b.cyl_kinds),
        floor_rects=np.asarray(rects, dtype=np.float64).reshape(-1, 4),
        noisy=noisy,
        furniture=list(names),
    )


def make_world(
    domain: str, room_id: int, seed: int = 0, version: int = GENERATOR_VERSION
) -> World:
    """The world of a domain and room id; the same arguments give the same world everywhere.

    ``seed`` selects another family of worlds (the manifests record it); 0 is the default set.
    ``version`` is the generator version to build (``SUPPORTED_VERSIONS``): old manifests and the
    bundled bags name theirs, so they keep their worlds when the generator moves on.
    """
    if version not in SUPPORTED_VERSIONS:
        raise WorldError(
            f"generator version {version} is not one this build makes "
            f"({', '.join(map(str, SUPPORTED_VERSIONS))})"
        )
    if domain == "living":
        if not 0 <= room_id < LIVING_ROOMS:
            raise WorldError(f"living room ids are 0-{LIVING_ROOMS - 1}, got {room_id}")
        rng = np.random.default_rng(stable_seed("world", domain, room_id, seed, version))
        return _build_living(rng, room_id, version)
    if domain == "apartment":
        # the apartment did not change in version 2: every version builds version 1's flats
        if not 0 <= room_id < APARTMENT_ROOMS:
            raise WorldError(f"apartment ids are 0-{APARTMENT_ROOMS - 1}, got {room_id}")
        rng = np.random.default_rng(stable_seed("world", domain, room_id, seed, 1))
        return _build_apartment(rng, room_id)
    raise WorldError(f"unknown domain {domain!r} (choose from {', '.join(DOMAINS)})")


def world_from_primitives(
    boxes=(),
    cylinders=(),
    floor_rects=((-5.0, -5.0, 5.0, 5.0),),
    domain="custom",
    room_id=0,
    noisy=False,
) -> World:
    """A hand-made world (tests, examples): boxes (cx, cy, yaw, hx, hy, z0, z1), cylinders
    (cx, cy, r, z0, z1)."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    cylinders = np.asarray(cylinders, dtype=np.float64).reshape(-1, 5)
    return World(
        domain=domain,
        room_id=room_id,
        seed=0,
        boxes=boxes,
        box_kinds=["box"] * len(boxes),
        cylinders=cylinders,
        cylinder_kinds=["cylinder"] * len(cylinders),
        floor_rects=np.asarray(floor_rects, dtype=np.float64).reshape(-1, 4),
        noisy=noisy,
    )


# --------------------------------------------------------------------------------------------
# the navigation experiments' larger cluttered room (the paper's modified FloorPlan227)

CLUTTERED_ROOMS = 1
#: the generator version the cluttered room is built at (its navigation tables name this room)
CLUTTERED_VERSION = 1


def make_cluttered_world(room_id: int = 0, seed: int = 0) -> World:
    """One larger living room, 9 m x 7.5 m, with furniture in the open as well as along the
    walls, so that most goals can be reached by several routes (the paper's second navigation
    setting: "a modified version of the living room FloorPlan227 due to its larger size and higher
    number of obstacles, and therefore, more possible paths"). Built from the living domain's
    furniture so that the models trained on living rooms apply; a function of its own, so the
    living rooms' generation is untouched. Walkways of 0.7-0.9 m keep every island passable."""
    rng = np.random.default_rng(
        stable_seed("world", "cluttered", room_id, seed, CLUTTERED_VERSION)
    )
    b = _Builder()
    W, D = 9.0, 7.5
    verts = [(0.0, 0.0), (W, 0.0), (W, D), (0.0, D)]
    edges = [(verts[k], verts[(k + 1) % 4]) for k in range(4)]
    door_w = 1.0
    gaps = [(2.0, -0.15, 2.0 + door_w, 0.0)]
    space = _Space("living", [(0.0, 0.0, W, D)], edges, [(2.0, 0.0, 2.0 + door_w, 0.9)])
    _walls(b, space, gaps, 0.15, CEILING_HEIGHT)
    _door_lintels(b, gaps, CEILING_HEIGHT)
    _shell(b, (0.0, 0.0, W, D), 1.6, CEILING_HEIGHT)
    room = _Room(rng, space, b, walkway=float(rng.uniform(0.7, 0.9)))
    sofa = room.against_wall(_sofa(rng, l_shaped=False), gap=(0.02, 0.1))
    if sofa is not None:
        room.in_front_of(sofa, _table(rng, "coffee_table", 1.1, 0.6, 0.42), (0.3, 0.5))
    room.against_wall(_tv_stand(rng))
    for _ in range(2):
        room.against_wall(_shelf(rng, tall=True))
    room.against_wall(_cabinet(rng, "sideboard"))
    # the islands that make several routes: a dining set, armchairs, tables and plants in the open
    room.in_open(_dining_set(rng))
    for _ in range(3):
        room.in_open(_armchair(rng))
    for _ in range(3):
        room.in_open(
            _table(
                rng,
                "side_table",
                rng.uniform(0.4, 0.6),
                rng.uniform(0.4, 0.6),
                rng.uniform(0.5, 0.65),
            ),
            wall_margin=0.8,
        )
    for _ in range(3):
        room.in_open(_plant(rng), wall_margin=0.8)
    for _ in range(3):
        room.in_open(_low_item(rng), wall_margin=0.8)
    for _ in range(3):
        room.in_corner(_plant(rng))
    room.in_corner(_floor_lamp(rng))
    return _finish(
        b, "cluttered", room_id, np.array(space.rects), False, room.names, CLUTTERED_VERSION
    )
