"""Depth cameras and 2D lasers by exact, vectorised ray casting against a world's primitives.

The sensors produce what the real messages carry (a depth image in metres with its intrinsics,
LaserScan ranges); the maps are then made by ``core.depth`` / ``core.laser`` exactly as the
occupancy_mapper node makes them, so simulated training data and deployment agree by
construction.

Every primitive is vertical (boxes turn about z only, cylinders stand upright), so a ray's hit
splits into a 2D problem in the floor plane (slab test in the box's frame, circle test for a
cylinder) giving an interval of the ray parameter, and a 1D test of the ray's height against the
primitive's [z0, z1]. For a level pinhole camera every pixel of a column has the same azimuth,
so the 2D part is solved once per (column, primitive) and only the primitives a column actually
crosses are tested against its pixels: a 160 x 160 image costs a few milliseconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.transforms import BODY_FROM_OPTICAL, pose_matrix
from .world import World

_EPS = 1e-9


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole depth camera (AI2THOR's 90 degree field of view, square pixels)."""

    width: int = 160
    height: int = 160
    hfov_deg: float = 90.0

    def __post_init__(self) -> None:
        if self.width < 2 or self.height < 2:
            raise ValueError(f"camera must be at least 2x2 pixels, got {self.width}x{self.height}")
        if not 0.0 < self.hfov_deg < 179.0:
            raise ValueError(
                f"camera field of view must be in (0, 179) degrees, got {self.hfov_deg}"
            )

    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy); pixel (u, v) looks along ((u - cx) / fx, (v - cy) / fy, 1)."""
        fx = (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)
        return fx, fx, (self.width - 1) / 2.0, (self.height - 1) / 2.0

    def k_matrix(self) -> list[float]:
        """CameraInfo.k, row-major 3x3."""
        fx, fy, cx, cy = self.intrinsics()
        return [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]


@dataclass(frozen=True)
class LaserSpec:
    """A planar laser; the defaults are a 90 degree Hokuyo-like scanner as on the paper's robot."""

    fov_deg: float = 90.0
    beams: int = 361
    range_min: float = 0.05
    range_max: float = 10.0
    height: float = 0.3

    def __post_init__(self) -> None:
        if self.beams < 2:
            raise ValueError(f"a laser needs at least 2 beams, got {self.beams}")
        if not 0.0 < self.fov_deg <= 360.0:
            raise ValueError(
                f"laser field of view must be in (0, 360] degrees, got {self.fov_deg}"
            )
        if not 0.0 <= self.range_min < self.range_max:
            raise ValueError("laser range_min must be >= 0 and below range_max")

    @property
    def angle_min(self) -> float:
        return -math.radians(self.fov_deg) / 2.0

    @property
    def angle_max(self) -> float:
        return math.radians(self.fov_deg) / 2.0

    @property
    def angle_increment(self) -> float:
        return (self.angle_max - self.angle_min) / (self.beams - 1)

    def angles(self) -> np.ndarray:
        return self.angle_min + self.angle_increment * np.arange(self.beams)

    def as_received(self) -> tuple[float, float, float, float, float]:
        """(angle_min, angle_max, angle_increment, range_min, range_max) as a node receives
        them: a LaserScan carries them as float32, so targets and truth map those values."""
        a_min, a_max, a_inc, r_min, r_max = (
            float(np.float32(v))
            for v in (
                self.angle_min,
                self.angle_max,
                self.angle_increment,
                self.range_min,
                self.range_max,
            )
        )
        return a_min, a_max, a_inc, r_min, r_max


@dataclass(frozen=True)
class SensorNoise:
    """Sensor imperfections of the test-only apartment domain (the real-data stand-in).

    Depth: Gaussian noise with sigma = depth_sigma0 + depth_sigma2 * d^2 (structured-light
    cameras get worse with the square of the range), random dropouts (NaN) and no return past
    depth_max_range. Laser: Gaussian range noise and dropouts (NaN, REP 117's 'erroneous').
    """

    depth_sigma0: float = 0.002
    depth_sigma2: float = 0.0025
    depth_dropout: float = 0.02
    depth_max_range: float = 8.0
    laser_sigma: float = 0.015
    laser_dropout: float = 0.01


NO_NOISE = SensorNoise(0.0, 0.0, 0.0, math.inf, 0.0, 0.0)


class Renderer:
    """Ray caster for one world; build once per world, render many poses."""

    def __init__(self, world: World, keep_boxes=None, keep_cylinders=None):
        self.world = world
        b = world.boxes if keep_boxes is None else world.boxes[keep_boxes]
        c = world.cylinders if keep_cylinders is None else world.cylinders[keep_cylinders]
        self._nb = len(b)
        self._box_c = b[:, 0:2]
        self._box_cos = np.cos(b[:, 2])
        self._box_sin = np.sin(b[:, 2])
        self._box_h = b[:, 3:5]
        self._cyl_c = c[:, 0:2]
        self._cyl_r2 = c[:, 2] ** 2
        self.z0 = np.concatenate([b[:, 5], c[:, 3]])
        self.z1 = np.concatenate([b[:, 6], c[:, 4]])
        self.ceiling = world.ceiling

    def culled_to(self, corners_xy: np.ndarray) -> "Renderer":
        """A renderer with only the primitives whose footprint may reach a convex region
        (its corners, world xy). Exact for every ray point inside that region when the rays
        start inside it: a ray leaves a convex region once and never comes back, so nothing
        outside can stand between the sensor and a point inside. The dataset only keeps
        points inside the robot's 5 m grid, so it renders against this much shorter list."""
        corners = np.asarray(corners_xy, dtype=np.float64)
        lo = corners.min(axis=0)
        hi = corners.max(axis=0)
        b = self.world.boxes
        c = self.world.cylinders
        rb = np.hypot(b[:, 3], b[:, 4])
        keep_b = (
            (b[:, 0] + rb >= lo[0])
            & (b[:, 0] - rb <= hi[0])
            & (b[:, 1] + rb >= lo[1])
            & (b[:, 1] - rb <= hi[1])
        )
        keep_c = (
            (c[:, 0] + c[:, 2] >= lo[0])
            & (c[:, 0] - c[:, 2] <= hi[0])
            & (c[:, 1] + c[:, 2] >= lo[1])
            & (c[:, 1] - c[:, 2] <= hi[1])
        )
        # separating axes of the region's edges (it is a rotated rectangle in practice)
        n = len(corners)
        for k in range(n):
            e = corners[(k + 1) % n] - corners[k]
            normal = np.array([e[1], -e[0]]) / max(np.hypot(*e), _EPS)  # outward for a CCW polygon
            limit = float((corners @ normal).max())
            keep_b &= b[:, 0:2] @ normal - rb <= limit
            keep_c &= c[:, 0:2] @ normal - c[:, 2] <= limit
        return Renderer(self.world, keep_b, keep_c)

    # -- the 2D part: interval of the ray parameter inside each primitive's footprint ---------
    def _intervals(self, ox: float, oy: float, hx: np.ndarray, hy: np.ndarray):
        """(M, C) entry/exit parameters of rays (ox, oy) + s (hx, hy) into every footprint."""
        with np.errstate(divide="ignore", invalid="ignore"):
            dx = ox - self._box_c[:, 0:1]
            dy = oy - self._box_c[:, 1:2]
            cb = self._box_cos[:, None]
            sb = self._box_sin[:, None]
            lx = cb * dx + sb * dy
            ly = -sb * dx + cb * dy
            ux = cb * hx + sb * hy
            uy = -sb * hx + cb * hy
            ax = self._box_h[:, 0:1]
            ay = self._box_h[:, 1:2]
            t1 = (-ax - lx) / ux
            t2 = (ax - lx) / ux
            t3 = (-ay - ly) / uy
            t4 = (ay - ly) / uy
            box_in = np.maximum(np.minimum(t1, t2), np.minimum(t3, t4))
            box_out = np.minimum(np.maximum(t1, t2), np.maximum(t3, t4))

            ex = ox - self._cyl_c[:, 0:1]
            ey = oy - self._cyl_c[:, 1:2]
            a = hx * hx + hy * hy
            bb = ex * hx + ey * hy  # half of the usual b
            cc = ex * ex + ey * ey - self._cyl_r2[:, None]
            disc = bb * bb - a * cc
            root = np.sqrt(disc)
            cyl_in = (-bb - root) / a
            cyl_out = (-bb + root) / a
            vertical = a <= _EPS  # a ray straight up or down: inside the circle or not
            if vertical.any():
                inside = cc <= 0.0
                cyl_in = np.where(vertical, np.where(inside, -np.inf, np.nan), cyl_in)
                cyl_out = np.where(vertical, np.where(inside, np.inf, np.nan), cyl_out)
        return np.concatenate([box_in, cyl_in]), np.concatenate([box_out, cyl_out])

    def cast(self, origin, hdirs: np.ndarray, slopes: np.ndarray) -> np.ndarray:
        """Ray parameter of the first hit for rays origin + s (hx, hy, slope).

        ``hdirs`` (C, 2) are the horizontal parts (one per column), ``slopes`` (C, R) or (1, R)
        the vertical parts of the C x R rays; returns s of shape (C, R) (floor z = 0 and the
        ceiling are planes, so every ray that is not horizontal hits something).
        """
        ox, oy, oz = (float(v) for v in origin)
        hdirs = np.asarray(hdirs, dtype=np.float64)
        slopes = np.asarray(slopes, dtype=np.float64)
        C = len(hdirs)
        R = slopes.shape[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            best = np.full((C, R), np.inf)
            best = np.where(slopes < 0, -oz / slopes, best)
            best = np.where(slopes > 0, (self.ceiling - oz) / slopes, best)
        if len(self.z0) == 0:
            return best
        s_in, s_out = self._intervals(ox, oy, hdirs[:, 0], hdirs[:, 1])
        with np.errstate(invalid="ignore"):
            crossed = s_out >= np.maximum(s_in, 0.0)
        m_idx, c_idx = np.nonzero(crossed)
        if len(m_idx) == 0:
            return best
        b = slopes[c_idx] if slopes.shape[0] == C else np.broadcast_to(slopes, (len(c_idx), R))
        with np.errstate(divide="ignore", invalid="ignore"):
            la = (self.z0[m_idx, None] - oz) / b
            lb = (self.z1[m_idx, None] - oz) / b
            entry = np.maximum(np.maximum(np.minimum(la, lb), s_in[m_idx, c_idx][:, None]), 0.0)
            leave = np.minimum(np.maximum(la, lb), s_out[m_idx, c_idx][:, None])
            hit = np.where(entry <= leave, entry, np.inf)
        order = np.argsort(c_idx, kind="stable")
        cols = c_idx[order]
        starts = np.flatnonzero(np.r_[True, cols[1:] != cols[:-1]])
        nearest = np.minimum.reduceat(hit[order], starts, axis=0)
        ucols = cols[starts]
        best[ucols] = np.minimum(best[ucols], nearest)
        return best

    def cast_rays(self, origin, dirs: np.ndarray) -> np.ndarray:
        """First-hit parameter t along arbitrary rays origin + t dirs (N, 3).

        Rays that share no azimuth (a tilted camera) cannot use the column trick; instead each
        primitive is tested only against the rays inside its angular extent seen from the
        origin (rays sorted by azimuth, a searchsorted range per primitive), which is a small
        part of all (primitive, ray) pairs for furniture a metre or more away.
        """
        ox, oy, oz = (float(v) for v in origin)
        d = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
        n = len(d)
        hx, hy, hz = d[:, 0], d[:, 1], d[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            best = np.full(n, np.inf)
            best = np.where(hz < 0, -oz / hz, best)
            best = np.where(hz > 0, (self.ceiling - oz) / hz, best)
        if len(self.z0) == 0 or n == 0:
            return best
        az = np.arctan2(hy, hx)
        order = np.argsort(az, kind="stable")
        az_sorted = az[order]
        centre, half = self._angular_extents(ox, oy)
        lo = centre - half
        hi = centre + half
        # up to two index ranges per primitive (its extent may wrap past +-pi)
        start_parts, stop_parts, owner_parts = [], [], []
        for shift in (-2 * np.pi, 0.0, 2 * np.pi):
            a = np.searchsorted(az_sorted, lo + shift, side="left")
            b = np.searchsorted(az_sorted, hi + shift, side="right")
            keep = b > a
            start_parts.append(a[keep])
            stop_parts.append(b[keep])
            owner_parts.append(np.flatnonzero(keep))
        starts = np.concatenate(start_parts)
        stops = np.concatenate(stop_parts)
        owners = np.concatenate(owner_parts)
        lengths = stops - starts
        total = int(lengths.sum())
        if total == 0:
            return best
        m_idx = np.repeat(owners, lengths)
        offsets = np.arange(total) - np.repeat(np.cumsum(lengths) - lengths, lengths)
        r_idx = order[np.repeat(starts, lengths) + offsets]
        # a ray that meets the floor (or ceiling) before it gets near a primitive cannot hit it:
        # compare the primitive's nearest possible distance with the ray's horizontal reach
        reach = best * np.hypot(hx, hy)
        keep = self._nearest_distance(ox, oy)[m_idx] <= reach[r_idx]
        m_idx, r_idx = m_idx[keep], r_idx[keep]
        s_in, s_out = self._pair_intervals(ox, oy, m_idx, hx[r_idx], hy[r_idx])
        b = hz[r_idx]
        with np.errstate(divide="ignore", invalid="ignore"):
            la = (self.z0[m_idx] - oz) / b
            lb = (self.z1[m_idx] - oz) / b
            entry = np.maximum(np.maximum(np.minimum(la, lb), s_in), 0.0)
            leave = np.minimum(np.maximum(la, lb), s_out)
            hit = entry <= leave
        np.minimum.at(best, r_idx[hit], entry[hit])
        return best

    def _nearest_distance(self, ox: float, oy: float) -> np.ndarray:
        """A lower bound of the horizontal distance from (ox, oy) to every footprint."""
        b = np.hypot(self._box_c[:, 0] - ox, self._box_c[:, 1] - oy) - np.hypot(
            self._box_h[:, 0], self._box_h[:, 1]
        )
        c = np.hypot(self._cyl_c[:, 0] - ox, self._cyl_c[:, 1] - oy) - np.sqrt(self._cyl_r2)
        return np.concatenate([b, c]) - 1e-6

    def _angular_extents(self, ox: float, oy: float):
        """Azimuth of every primitive's centre seen from (ox, oy) and the half-width of the
        angle its footprint covers (pi where the origin is within its bounding circle)."""
        bc = self._box_c
        cos_b, sin_b = self._box_cos, self._box_sin
        hxb, hyb = self._box_h[:, 0], self._box_h[:, 1]
        b_centre = np.arctan2(bc[:, 1] - oy, bc[:, 0] - ox)
        corners_x = (
            bc[:, 0:1]
            + np.array([-1, 1, 1, -1]) * hxb[:, None] * cos_b[:, None]
            - np.array([-1, -1, 1, 1]) * hyb[:, None] * sin_b[:, None]
        )
        corners_y = (
            bc[:, 1:2]
            + np.array([-1, 1, 1, -1]) * hxb[:, None] * sin_b[:, None]
            + np.array([-1, -1, 1, 1]) * hyb[:, None] * cos_b[:, None]
        )
        rel = np.arctan2(corners_y - oy, corners_x - ox) - b_centre[:, None]
        rel = (rel + np.pi) % (2 * np.pi) - np.pi
        b_half = np.abs(rel).max(axis=1) + 1e-9
        near = np.hypot(bc[:, 0] - ox, bc[:, 1] - oy) <= np.hypot(hxb, hyb) + 1e-6
        b_half[near] = np.pi
        cc = self._cyl_c
        dist = np.hypot(cc[:, 0] - ox, cc[:, 1] - oy)
        c_centre = np.arctan2(cc[:, 1] - oy, cc[:, 0] - ox)
        r = np.sqrt(self._cyl_r2)
        with np.errstate(invalid="ignore", divide="ignore"):
            c_half = np.where(
                dist > r + 1e-6, np.arcsin(np.clip(r / dist, 0.0, 1.0)) + 1e-9, np.pi
            )
        return np.concatenate([b_centre, c_centre]), np.concatenate([b_half, c_half])

    def _pair_intervals(
        self, ox: float, oy: float, m_idx: np.ndarray, hx: np.ndarray, hy: np.ndarray
    ):
        """Entry/exit parameters of ray k into primitive m_idx[k] (1-D over the pairs).

        Per-primitive terms are computed once for this origin and gathered as rows.
        """
        nb = self._nb
        s_in = np.empty(len(m_idx))
        s_out = np.empty(len(m_idx))
        is_box = m_idx < nb
        with np.errstate(divide="ignore", invalid="ignore"):
            dx = ox - self._box_c[:, 0]
            dy = oy - self._box_c[:, 1]
            cb, sb = self._box_cos, self._box_sin
            table = np.stack(
                [
                    cb,
                    sb,
                    cb * dx + sb * dy,
                    -sb * dx + cb * dy,
                    self._box_h[:, 0],
                    self._box_h[:, 1],
                ],
                axis=1,
            )
            rows = table[m_idx[is_box]]
            bx, by = hx[is_box], hy[is_box]
            ux = rows[:, 0] * bx + rows[:, 1] * by
            uy = rows[:, 0] * by - rows[:, 1] * bx
            t1 = (-rows[:, 4] - rows[:, 2]) / ux
            t2 = (rows[:, 4] - rows[:, 2]) / ux
            t3 = (-rows[:, 5] - rows[:, 3]) / uy
            t4 = (rows[:, 5] - rows[:, 3]) / uy
            s_in[is_box] = np.maximum(np.minimum(t1, t2), np.minimum(t3, t4))
            s_out[is_box] = np.minimum(np.maximum(t1, t2), np.maximum(t3, t4))
            if nb < len(self.z0):
                ex = ox - self._cyl_c[:, 0]
                ey = oy - self._cyl_c[:, 1]
                ctable = np.stack([ex, ey, ex * ex + ey * ey - self._cyl_r2], axis=1)
                crow = ctable[m_idx[~is_box] - nb]
                cx_, cy_ = hx[~is_box], hy[~is_box]
                a = cx_ * cx_ + cy_ * cy_
                bb = crow[:, 0] * cx_ + crow[:, 1] * cy_
                cc = crow[:, 2]
                root = np.sqrt(bb * bb - a * cc)
                ci = (-bb - root) / a
                co = (-bb + root) / a
                vertical = a <= _EPS
                ci = np.where(vertical, np.where(cc <= 0.0, -np.inf, np.nan), ci)
                co = np.where(vertical, np.where(cc <= 0.0, np.inf, np.nan), co)
                s_in[~is_box] = ci
                s_out[~is_box] = co
        return s_in, s_out

    # -- sensors ----------------------------------------------------------------------------
    def depth_image(
        self,
        robot_pose,
        camera_pose=(0.0, 0.0, 0.5, 0.0, 0.0, 0.0),
        spec: CameraSpec = CameraSpec(),
        noise: SensorNoise | None = None,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """(H, W) float32 depth (optical z, metres; NaN = no return) seen from a camera at
        ``camera_pose`` = (x, y, z, roll, pitch, yaw) in base_link (body frame, x forward, the
        DepthCameraModel convention) of a robot at world ``robot_pose`` = (x, y, yaw)."""
        px, py, pyaw = robot_pose
        world_cam = pose_matrix(px, py, 0.0, 0.0, 0.0, pyaw) @ pose_matrix(*camera_pose)
        rot = world_cam[:3, :3]
        origin = world_cam[:3, 3]
        fx, fy, cx, cy = spec.intrinsics()
        xn = (np.arange(spec.width) - cx) / fx
        yn = (np.arange(spec.height) - cy) / fy
        if abs(rot[2, 2] - 1.0) < 1e-12:
            # level camera: body ray (1, -xn, -yn); its optical z (the depth) is the parameter
            hdirs = np.stack([np.ones_like(xn), -xn], axis=1) @ rot[:2, :2].T
            depth = self.cast(origin, hdirs, -yn[None, :]).T
        else:
            vv, uu = np.meshgrid(yn, xn, indexing="ij")
            optical = np.stack([uu, vv, np.ones_like(uu)], axis=-1).reshape(-1, 3)
            dirs = optical @ (rot @ BODY_FROM_OPTICAL).T
            depth = self.cast_rays(origin, dirs).reshape(spec.height, spec.width)
        depth = depth.astype(np.float32)
        if noise is not None and noise != NO_NOISE:
            depth = _noisy_depth(
                depth, noise, rng if rng is not None else np.random.default_rng(0)
            )
        return depth

    def depth_frame(
        self,
        robot_pose,
        camera_pose=(0.0, 0.0, 0.5, 0.0, 0.0, 0.0),
        spec: CameraSpec = CameraSpec(),
        noise: SensorNoise | None = None,
        rng: np.random.Generator | None = None,
    ) -> tuple[np.ndarray, list[float]]:
        """(depth in metres, CameraInfo.k): what an Image + CameraInfo pair carries."""
        return self.depth_image(robot_pose, camera_pose, spec, noise, rng), spec.k_matrix()

    def laser_scan(
        self,
        robot_pose,
        laser_pose=(0.0, 0.0, 0.0),
        spec: LaserSpec = LaserSpec(),
        noise: SensorNoise | None = None,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """LaserScan.ranges (float32, metres) of a laser at ``laser_pose`` = (x, y, yaw) in
        base_link, ``spec.height`` above the floor; +inf where nothing is within range_max."""
        px, py, pyaw = robot_pose
        lx, ly, lyaw = laser_pose
        c, s = math.cos(pyaw), math.sin(pyaw)
        origin = (px + c * lx - s * ly, py + s * lx + c * ly, spec.height)
        ang = pyaw + lyaw + spec.angles()
        hdirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        ranges = self.cast(origin, hdirs, np.zeros((1, 1)))[:, 0]
        if noise is not None and noise != NO_NOISE:
            rng = rng if rng is not None else np.random.default_rng(0)
            ranges = ranges + rng.normal(0.0, noise.laser_sigma, size=ranges.shape)
            ranges[rng.random(ranges.shape) < noise.laser_dropout] = np.nan
        ranges = ranges.astype(np.float32)
        ranges[ranges > spec.range_max] = np.inf
        ranges[ranges < spec.range_min] = -np.inf
        return ranges


def _noisy_depth(depth: np.ndarray, noise: SensorNoise, rng: np.random.Generator) -> np.ndarray:
    sigma = noise.depth_sigma0 + noise.depth_sigma2 * depth.astype(np.float64) ** 2
    out = depth + rng.normal(0.0, 1.0, size=depth.shape) * sigma
    out[rng.random(depth.shape) < noise.depth_dropout] = np.nan
    out[depth > noise.depth_max_range] = np.nan
    return out.astype(np.float32)
