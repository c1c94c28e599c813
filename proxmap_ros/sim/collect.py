"""The paper's self-supervised pairs: one view in, three views (and the robot's path) fused out.

At every pose (a 0.5 m grid over the reachable floor, yaw in 45 degree steps) Cam_Center looks
from the robot, Cam_Left and Cam_Right from 0.3 m to its left and right, turned 30 degrees
outward. All three images are turned into counts in Cam_Center's ``base_link`` by the node's own
``core.depth.depth_to_counts`` (each side camera simply is a camera mounted at (0, +-0.3) with a
yaw of +-30 degrees), the target is ``core.grid.fuse_views`` of the three, and pairs whose target
is more than 20% occupied are dropped (the robot is facing a wall; nothing to learn).

The three cameras stand at the robot's own x, so none of them sees the floor a 0.5 m high camera
misses just ahead (x < 0.5 m), and a model trained on them learns to leave that strip unknown;
yet that strip is where a robot that has just turned on the spot loses its speed. Path views
(``CollectionParams.path_views``) add views from the robot's own way: from behind, with the
heading of the pose or, where the robot turned on the spot to it, the heading it came with
(``path_turns_deg``), which see the strip; and further ahead, which see what the next seconds of
driving show.

The laser variant is the same with a 90 degree laser through ``core.laser.scan_to_counts`` (its
default visibility-polygon mode, as the node runs it); the Wei et al. baseline pairs a lower and
a higher downward-tilted camera at the same pose.

Everything that decides a pair is in ``CollectionParams`` (stored in dataset manifests), and every
random draw comes from a generator seeded by (seed, domain, room, pose), so a pair does not depend
on which worker made it or in what order.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..core.depth import DepthCameraModel, depth_to_counts
from ..core.errors import InputRejected
from ..core.grid import OCCUPIED, PROXIMAL_GRID, UNKNOWN, counts_to_class, fuse_views
from ..core.laser import LaserModel, scan_to_counts
from ..core.transforms import se2_apply
from .freespace import FreeSpaceMap, free_space_map
from .laser_draw import draw_laser, spurious_returns
from .nearfield import NearFieldTally
from .render import NO_NOISE, CameraSpec, LaserSpec, Renderer, SensorNoise
from .world import GENERATOR_VERSION, World, make_world

SENSORS = ("depth", "laser", "wei")

#: the fraction of poses a split keeps unless told otherwise, so that the default sets come
#: close to the paper's sizes (about 6000 living training pairs, 2000 living test pairs and
#: 5000 HM3D test pairs): every training pose is used, the test rooms are subsampled
DEFAULT_SCALE = {
    ("living", "train"): 1.0,
    ("living", "val"): 1.0,
    ("living", "test"): 0.7,
    ("apartment", "test"): 1.0,
}


def default_scale(domain: str, split: str) -> float:
    return DEFAULT_SCALE.get((domain, split), 1.0)


@dataclass(frozen=True)
class CollectionParams:
    """Every number that shapes a dataset (flat, so a manifest stores and restores it as is)."""

    sensor: str = "depth"
    seed: int = 0  # world family and pose randomness
    world_version: int = GENERATOR_VERSION  # which generator version builds the worlds (world.py)
    scale: float = 1.0  # keep this fraction of the poses (seeded per pose): quick small sets
    # poses (paper: 0.5 m grid, 45 degree steps)
    grid_step: float = 0.5
    yaw_step_deg: float = 45.0
    robot_radius: float = 0.2
    free_map_resolution: float = 0.05
    sides_must_be_free: bool = True  # Cam_Left/Right positions must be reachable robot positions
    # the three views (paper: 0.3 m to the sides, 30 degrees outward)
    side_offset: float = 0.3
    side_yaw_deg: float = 30.0
    side_outward: bool = True
    max_occupied_fraction: float = 0.2
    # of what the fraction is taken: "known" cells of the target (the paper's reason for the
    # filter, a robot facing a wall close up, shows as a small map that is mostly wall) or
    # "all" 256 x 256 cells (a sensor 0.5 m up sees obstacle surfaces as thin lines, so that
    # basis almost never reaches 20%)
    occupied_basis: str = "known"
    # depth camera (AI2THOR-like: 90 degree FoV, 0.5 m above the floor)
    camera_width: int = 160
    camera_height: int = 160
    camera_hfov_deg: float = 90.0
    camera_z: float = 0.5
    floor_tolerance: float = 0.05
    max_obstacle_height: float = 1.0
    min_range: float = 0.1
    max_range: float = 10.0
    # core.depth floor fill, as the occupancy_mapper node does by default
    depth_floor_fill: bool = True
    # laser (the paper's real robot: a 90 degree Hokuyo)
    laser_fov_deg: float = 90.0
    laser_beams: int = 361
    laser_range_min: float = 0.05
    laser_range_max: float = 10.0
    laser_height: float = 0.3
    laser_mode: str = "polygon"
    laser_polygon_max_gap: float = 0.2
    # laser drawn per pair (``draw_laser``): one model for a 90 degree SICK and a 360 degree LDS
    laser_randomize: bool = False
    laser_fov_range_deg: tuple[float, float] = (90.0, 360.0)
    laser_step_range_deg: tuple[float, float] = (0.25, 1.0)
    laser_range_max_range: tuple[float, float] = (3.5, 12.0)
    laser_sigma_max: float = 0.03  # range noise sigma drawn in [0, this] m
    laser_dropout_max: float = 0.05  # share of beams with no reading (NaN), drawn in [0, this]
    # share of beams with a spurious short return, drawn in [0, this]
    laser_spurious_max: float = 0.01
    # Wei et al. (the authors' baseline code: 1.5 m / 30 degrees and 2.0 m / 38 degrees down)
    wei_low_z: float = 1.5
    wei_low_pitch_deg: float = 30.0
    wei_high_z: float = 2.0
    wei_high_pitch_deg: float = 38.0
    # sensor noise: "auto" = only in noisy domains (apartment), "on", "off"
    noise: str = "auto"
    noise_depth_sigma0: float = SensorNoise.depth_sigma0
    noise_depth_sigma2: float = SensorNoise.depth_sigma2
    noise_depth_dropout: float = SensorNoise.depth_dropout
    noise_depth_max_range: float = SensorNoise.depth_max_range
    noise_laser_sigma: float = SensorNoise.laser_sigma
    noise_laser_dropout: float = SensorNoise.laser_dropout
    keep_views: bool = False  # also store the left/right (or higher camera) counts
    # views from the robot's own way, fused into the target: metres along the heading (negative
    # = behind), the same camera. A view counts only where a robot could stand
    # (``usable_path_views``). () = the paper's three views; manifests made before the field
    # existed have none
    path_views: tuple[float, ...] = ()
    # each view from behind also from a robot that came with its heading turned by these angles
    # (degrees) and turned on the spot at the pose: the strip ahead after such a turn was in
    # front of it on the way there
    path_turns_deg: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.sensor not in SENSORS:
            raise ValueError(f"sensor must be one of {', '.join(SENSORS)}, got {self.sensor!r}")
        if not 0.0 < self.scale <= 1.0:
            raise ValueError(f"scale must be in (0, 1], got {self.scale}")
        if self.grid_step <= 0 or self.yaw_step_deg <= 0:
            raise ValueError("grid_step and yaw_step_deg must be positive")
        if not 0.0 < self.max_occupied_fraction <= 1.0:
            raise ValueError("max_occupied_fraction must be in (0, 1]")
        if self.occupied_basis not in ("known", "all"):
            raise ValueError(f"occupied_basis must be known or all, got {self.occupied_basis!r}")
        if self.noise not in ("auto", "on", "off"):
            raise ValueError(f"noise must be auto, on or off, got {self.noise!r}")
        if any(not math.isfinite(d) or d == 0.0 for d in self.path_views):
            raise ValueError(f"path_views must be finite and non-zero, got {self.path_views}")
        if self.path_turns_deg and not any(d < 0 for d in self.path_views):
            raise ValueError("path_turns_deg turns the views from behind: path_views has none")
        if self.path_views and self.sensor == "wei":
            # Wei et al.'s pairs are two cameras at one pose; path views would change the baseline
            raise ValueError("path_views apply to the depth and laser pairs, not to wei")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "CollectionParams":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown collection parameters {sorted(unknown)}")
        # manifests written before depth floor fill existed were made without it, and those
        # written before world_version existed with version 1's worlds; they must still
        # regenerate bit for bit
        # JSON lists back to tuples
        d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**{"depth_floor_fill": False, "world_version": 1, **d})

    # -- derived sensor objects -----------------------------------------------------------
    def camera(self) -> CameraSpec:
        return CameraSpec(self.camera_width, self.camera_height, self.camera_hfov_deg)

    def laser(self) -> LaserSpec:
        return LaserSpec(
            self.laser_fov_deg,
            self.laser_beams,
            self.laser_range_min,
            self.laser_range_max,
            self.laser_height,
        )

    def sensor_noise(self, world: World) -> SensorNoise:
        if self.noise == "off" or (self.noise == "auto" and not world.noisy):
            return NO_NOISE
        return SensorNoise(
            self.noise_depth_sigma0,
            self.noise_depth_sigma2,
            self.noise_depth_dropout,
            self.noise_depth_max_range,
            self.noise_laser_sigma,
            self.noise_laser_dropout,
        )

    def side_poses(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(x, y, yaw) in Cam_Center's base_link of Cam_Left and Cam_Right."""
        yaw = math.radians(self.side_yaw_deg) * (1.0 if self.side_outward else -1.0)
        return (0.0, self.side_offset, yaw), (0.0, -self.side_offset, -yaw)

    def path_mounts(self) -> tuple[tuple[float, float, float], ...]:
        """(x, y, yaw) in the pose's base_link of every path view, in the order they are fused:
        per offset of ``path_views``, behind ones with the pose's heading then each turn."""
        mounts = []
        for d in self.path_views:
            turns = (0.0,) + tuple(self.path_turns_deg) if d < 0 else (0.0,)
            for turn in turns:
                b = math.radians(turn)
                mounts.append((d * math.cos(b), d * math.sin(b), b))
        return tuple(mounts)

    def depth_model(self, x=0.0, y=0.0, z=None, pitch=0.0, yaw=0.0) -> DepthCameraModel:
        return DepthCameraModel(
            x=x,
            y=y,
            z=self.camera_z if z is None else z,
            pitch=pitch,
            yaw=yaw,
            floor_tolerance=self.floor_tolerance,
            max_obstacle_height=self.max_obstacle_height,
            min_range=self.min_range,
            max_range=self.max_range,
            floor_fill=self.depth_floor_fill,
        )

    def laser_model(self, x=0.0, y=0.0, yaw=0.0) -> LaserModel:
        return LaserModel(
            x=x, y=y, yaw=yaw, mode=self.laser_mode, polygon_max_gap=self.laser_polygon_max_gap
        )


@dataclass
class RoomContext:
    """What every pose of one world needs, built once per worker and room."""

    world: World
    renderer: Renderer
    free_map: FreeSpaceMap
    positions: np.ndarray  # (P, 2) world xy of the reachable grid points
    yaws: np.ndarray  # (Y,) rad


_DOMAIN_CODE = {"living": 1, "apartment": 2}


def room_context(
    domain: str, room_id: int, params: CollectionParams, world: World | None = None
) -> RoomContext:
    world = (
        make_world(domain, room_id, params.seed, params.world_version) if world is None else world
    )
    free = free_space_map(
        world,
        params.robot_radius,
        params.free_map_resolution,
        params.max_obstacle_height,
        params.floor_tolerance,
    )
    bx0, by0, bx1, by1 = world.bounds
    xs = np.arange(bx0 + params.grid_step / 2, bx1, params.grid_step)
    ys = np.arange(by0 + params.grid_step / 2, by1, params.grid_step)
    gx, gy = np.meshgrid(xs, ys)
    ok = free.is_free(gx, gy)
    positions = np.stack([gx[ok], gy[ok]], axis=1)
    n_yaw = int(round(360.0 / params.yaw_step_deg))
    yaws = np.radians(params.yaw_step_deg) * np.arange(n_yaw)
    return RoomContext(world, Renderer(world), free, positions, yaws)


@lru_cache(maxsize=4)
def _cached_context(domain: str, room_id: int, params_items: tuple) -> RoomContext:
    return room_context(domain, room_id, CollectionParams(**dict(params_items)))


def pose_rng(
    params: CollectionParams, domain: str, room_id: int, pose_index: int
) -> np.random.Generator:
    return np.random.default_rng([params.seed, _DOMAIN_CODE.get(domain, 0), room_id, pose_index])


def grid_corners_world(pose, behind: float = 0.0) -> np.ndarray:
    """The proximal grid's four corners (CCW) in the world for a robot pose (x, y, yaw),
    stretched ``behind`` metres backwards: the culled renderer is exact only for rays that start
    inside the region, and a path view from behind starts behind the grid."""
    g = PROXIMAL_GRID
    x0 = g.origin_x - max(behind, 0.0)
    local = np.array(
        [
            [x0, g.origin_y],
            [g.origin_x + g.extent, g.origin_y],
            [g.origin_x + g.extent, g.origin_y + g.extent],
            [x0, g.origin_y + g.extent],
        ]
    )
    return se2_apply(pose, local)


def usable_path_views(free_map: FreeSpaceMap, pose, params: CollectionParams) -> list[bool]:
    """Which of ``params.path_mounts()`` a robot at ``pose`` could have had: those whose position
    is reachable floor (the robot fits there and can drive there), as the side views must be. The
    way between need not be straight: what stands between is seen, as it would be."""
    mounts = params.path_mounts()
    if not mounts:
        return []
    xy = se2_apply(pose, np.array([m[:2] for m in mounts]))
    return [bool(v) for v in free_map.is_free(xy[:, 0], xy[:, 1])]


def view_counts(
    renderer: Renderer,
    pose,
    params: CollectionParams,
    noise: SensorNoise,
    rng: np.random.Generator,
    path_mounts: tuple[tuple[float, float, float], ...] = (),
) -> tuple[np.ndarray, list[np.ndarray]]:
    """(input counts, [counts of every view that the target fuses]) at one robot pose: the
    input, Cam_Left, Cam_Right, then a view from each of ``path_mounts`` ((x, y, yaw) in
    base_link; the caller picks them from ``params.path_mounts()`` with ``usable_path_views``).

    Sensor images go through the same core functions the occupancy_mapper node calls. The path
    views come last, so the input and the side views draw the same noise as without them.
    """
    behind = -min((0.0,) + tuple(m[0] for m in path_mounts))
    local = renderer.culled_to(grid_corners_world(pose, behind))
    mounts = ((0.0, 0.0, 0.0),) + params.side_poses() + tuple(path_mounts)
    if params.sensor == "depth":
        spec = params.camera()
        fx, fy, cx, cy = spec.intrinsics()
        views = []
        for x, y, yaw in mounts:
            depth = local.depth_image(
                pose, (x, y, params.camera_z, 0.0, 0.0, yaw), spec, noise, rng
            )
            views.append(
                depth_to_counts(depth, fx, fy, cx, cy, params.depth_model(x=x, y=y, yaw=yaw))
            )
        return views[0], views
    if params.sensor == "laser":
        laser = params.laser()
        draw = None
        if params.laser_randomize:
            draw = draw_laser(params, rng)
            laser = draw.spec
        scan_geometry = laser.as_received()
        views = []
        for k, (x, y, yaw) in enumerate(mounts):
            if draw is None:
                ranges = local.laser_scan(pose, (x, y, yaw), laser, noise, rng)
            elif k == 0:  # the input: the drawn sensor's noise, dropouts and spurious returns
                ranges = spurious_returns(
                    local.laser_scan(pose, (x, y, yaw), laser, draw.noise, rng),
                    laser,
                    draw.spurious,
                    rng,
                )
            else:  # the target's views: the same sensor, clean, so the target stays ground truth
                ranges = local.laser_scan(pose, (x, y, yaw), laser, NO_NOISE, rng)
            views.append(scan_to_counts(ranges, *scan_geometry, params.laser_model(x, y, yaw)))
        return views[0], views
    # Wei et al.: the same pose, a lower and a higher camera tilted down
    spec = params.camera()
    fx, fy, cx, cy = spec.intrinsics()
    views = []
    for z, pitch_deg in (
        (params.wei_low_z, params.wei_low_pitch_deg),
        (params.wei_high_z, params.wei_high_pitch_deg),
    ):
        pitch = math.radians(pitch_deg)
        depth = local.depth_image(pose, (0.0, 0.0, z, 0.0, pitch, 0.0), spec, noise, rng)
        views.append(depth_to_counts(depth, fx, fy, cx, cy, params.depth_model(z=z, pitch=pitch)))
    return views[0], views


def occupied_fraction(counts, basis: str = "known") -> float:
    """Fraction of occupied cells, of the known (free or occupied) cells or of all cells."""
    classes = counts_to_class(counts)
    occupied = int((classes == OCCUPIED).sum())
    if basis == "all":
        return occupied / classes.size
    known = int((classes != UNKNOWN).sum())
    return occupied / known if known else 1.0


def collect_room_yaw(
    domain: str,
    room_id: int,
    yaw_index: int,
    params: CollectionParams,
    context: RoomContext | None = None,
) -> dict:
    """All pairs of one room at one of the yaw steps: a unit of work for one worker.

    Returns ``{"arrays": {name: stacked array} or None, "stats": {...}, "near_field": sums}``.
    The occupied filter looks at the paper's three views only, so path views change what a
    target knows, never which poses are kept.
    """
    ctx = context or _cached_context(domain, room_id, tuple(sorted(params.to_dict().items())))
    noise = params.sensor_noise(ctx.world)
    n_yaw = len(ctx.yaws)
    yaw = float(ctx.yaws[yaw_index])
    stats = {"poses": 0, "sides_blocked": 0, "too_occupied": 0, "rejected": 0, "kept": 0}
    rows: dict[str, list] = {
        k: [] for k in ("inputs", "targets", "room_id", "pose", "pose_index", "occupied_fraction")
    }
    if params.keep_views:
        rows["views"] = []
    if params.path_views:
        rows["path_views"] = []
    tally = NearFieldTally()
    left, right = params.side_poses()
    for p, (x, y) in enumerate(ctx.positions):
        pose_index = p * n_yaw + yaw_index
        rng = pose_rng(params, domain, room_id, pose_index)
        if params.scale < 1.0 and rng.random() >= params.scale:
            continue
        stats["poses"] += 1
        pose = (float(x), float(y), yaw)
        if params.sides_must_be_free and params.sensor != "wei":
            sides = se2_apply(pose, np.array([left[:2], right[:2]]))
            if not ctx.free_map.is_free(sides[:, 0], sides[:, 1]).all():
                stats["sides_blocked"] += 1
                continue
        usable = usable_path_views(ctx.free_map, pose, params)
        mounts = tuple(m for m, ok in zip(params.path_mounts(), usable) if ok)
        try:
            inp, views = view_counts(ctx.renderer, pose, params, noise, rng, mounts)
        except InputRejected:
            stats["rejected"] += 1
            continue
        three = views[: len(views) - len(mounts)]
        target = fuse_views(*views)
        frac = occupied_fraction(fuse_views(*three) if mounts else target, params.occupied_basis)
        if frac > params.max_occupied_fraction:
            stats["too_occupied"] += 1
            continue
        stats["kept"] += 1
        tally.add(inp, target)
        rows["inputs"].append(inp)
        rows["targets"].append(target)
        rows["room_id"].append(np.int32(room_id))
        rows["pose"].append(np.array(pose, dtype=np.float32))
        rows["pose_index"].append(np.int32(pose_index))
        rows["occupied_fraction"].append(np.float32(frac))
        if params.path_views:
            rows["path_views"].append(np.array(usable, dtype=bool))
        if params.keep_views:
            # one slot per configured view; a path view the robot could not have had stays all
            # zero counts, which Eq. 1 ignores, so the target is still the fusion of the stack
            path = iter(views[len(three) :])
            empty = np.zeros_like(inp)
            rows["views"].append(
                np.stack(list(three[1:]) + [next(path) if ok else empty for ok in usable])
            )
    arrays = {k: np.stack(v) for k, v in rows.items()} if stats["kept"] else None
    return {
        "arrays": arrays,
        "stats": stats,
        "near_field": tally.to_sums(),
        "room_id": room_id,
        "yaw_index": yaw_index,
    }
