"""The methods of Table III: what the robot senses and how the observed grid is completed.

Every method ends in ``complete_counts`` (core.completion), the function the predictor node
publishes with, so navigation measures exactly what the node would send the speed governor:
the observed-only Baseline and 3-Cameras with no filled cells, the learned models with their
classes and probabilities, and the non-learned fills with their classes and a probability of 1.

Sensing goes through the occupancy_mapper's functions (``core.depth.depth_to_counts``,
``core.laser.scan_to_counts``) on images and scans from ``sim.render``, with the camera and laser
set-ups of ``sim.collect.CollectionParams``; 3-Cameras and Wei et al. call ``sim.collect
.view_counts`` itself, so their robots carry exactly the dataset's camera rigs.
"""

from __future__ import annotations

import dataclasses

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..core import grid as g
from ..core.completion import ConfidenceMapping, complete_counts
from ..core.depth import depth_to_counts
from ..core.laser import scan_to_counts
from ..inputs import PROFILES
from ..sim.collect import CollectionParams, grid_corners_world, view_counts
from ..sim.freespace import obstacle_clearance
from ..sim.render import Renderer, SensorNoise
from ..sim.world import World

SENSORS = ("depth", "laser", "three", "wei")
FILLS = ("none", "model", "nearest", "oracle")


@dataclass(frozen=True)
class Method:
    name: str
    label: str
    # depth | laser | three (Cam_Center + Cam_Left + Cam_Right, Eq. 1) | wei (lower tilted camera)
    sensor: str
    fill: str  # none | model | nearest | oracle
    model: str | None = None  # file under the package's models/

    def __post_init__(self) -> None:
        if (
            self.sensor not in SENSORS
            or self.fill not in FILLS
            or (self.fill == "model") != bool(self.model)
        ):
            raise ValueError(f"bad method definition {self}")


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("baseline", "Baseline (no prediction)", "depth", "none"),
        Method("wei", "Wei et al. (MSE)", "wei", "model", "variants/wei.pt"),
        Method("reg-mse", "Reg-UNet (MSE)", "depth", "model", "variants/reg-mse.pt"),
        Method("class-gan", "Class-GAN", "depth", "model", "variants/class-gan.pt"),
        Method("nearest", "Nearest known cell", "depth", "nearest"),
        Method("proxmap", "ProxMaP", "depth", "model", PROFILES["depth"].model_file),
        Method("three-cameras", "3-Cameras (no prediction)", "three", "none"),
        Method("oracle", "Oracle (true local map)", "depth", "oracle"),
        Method("baseline-laser", "Baseline, 90 deg laser", "laser", "none"),
        Method(
            "proxmap-laser", "ProxMaP, 90 deg laser", "laser", "model", PROFILES["scan"].model_file
        ),
    )
}


def method(name: str) -> Method:
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r} (choose from {', '.join(METHODS)})")
    return METHODS[name]


def render(
    renderer: Renderer,
    pose,
    sensor: str,
    params: CollectionParams,
    noise: SensorNoise,
    rng: np.random.Generator,
) -> np.ndarray:
    """What the robot's one forward sensor returns at ``pose``: the depth image [m] of the
    camera, or the laser's ranges [m] (``sensor`` depth or laser), as a driver would publish
    them to the occupancy_mapper."""
    local = renderer.culled_to(grid_corners_world(pose))
    if sensor == "depth":
        return local.depth_image(
            pose, (0.0, 0.0, params.camera_z, 0.0, 0.0, 0.0), params.camera(), noise, rng
        )
    if sensor == "laser":
        return local.laser_scan(pose, (0.0, 0.0, 0.0), params.laser(), noise, rng)
    raise ValueError(f"render draws the depth camera or the laser, not {sensor!r}")


def sense(
    renderer: Renderer,
    pose,
    sensor: str,
    params: CollectionParams,
    noise: SensorNoise,
    rng: np.random.Generator,
) -> np.ndarray:
    """The observed counts of one step (what occupancy_mapper would publish, as counts)."""
    if sensor == "three":
        _, views = view_counts(
            renderer, pose, CollectionParams(**{**params.to_dict(), "sensor": "depth"}), noise, rng
        )
        return g.fuse_views(*views)
    if sensor == "wei":
        inp, _ = view_counts(
            renderer, pose, CollectionParams(**{**params.to_dict(), "sensor": "wei"}), noise, rng
        )
        return inp
    reading = render(renderer, pose, sensor, params, noise, rng)
    if sensor == "depth":
        return depth_to_counts(reading, *params.camera().intrinsics(), params.depth_model())
    return scan_to_counts(reading, *params.laser().as_received(), params.laser_model())


@dataclass
class TruthRaster:
    """The true occupancy of a world on a fine raster (for the Oracle): occupied inside every
    obstacle footprint the sensors call occupied, free on the floor, unknown elsewhere."""

    classes: np.ndarray
    origin: tuple[float, float]
    resolution: float
    _local: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def of(cls, world: World, params: CollectionParams, resolution: float = 0.02) -> "TruthRaster":
        bx0, by0, bx1, by1 = world.bounds
        m = 2.0
        xs = np.arange(bx0 - m, bx1 + m, resolution) + resolution / 2
        ys = np.arange(by0 - m, by1 + m, resolution) + resolution / 2
        gx, gy = np.meshgrid(xs, ys)
        dist = obstacle_clearance(
            world, gx, gy, params.max_obstacle_height, params.floor_tolerance, cap=resolution
        )
        classes = np.full(gx.shape, g.UNKNOWN, dtype=np.int64)
        classes[world.inside_floor(gx, gy)] = g.FREE
        classes[dist <= 0.0] = g.OCCUPIED
        return cls(classes, (bx0 - m, by0 - m), resolution)

    def local(self, pose) -> np.ndarray:
        from ..core.transforms import se2_apply

        if self._local is None:
            x, y = g.PROXIMAL_GRID.cell_centers()
            self._local = np.stack([x, y], axis=-1)
        w = se2_apply(pose, self._local)
        c = np.floor((w[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        r = np.floor((w[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        ok = (r >= 0) & (r < self.classes.shape[0]) & (c >= 0) & (c < self.classes.shape[1])
        out = np.full(r.shape, g.UNKNOWN, dtype=np.int64)
        out[ok] = self.classes[r[ok], c[ok]]
        return out


def model_file(model: str, models_dir: str = ""):
    """A method's model: under ``models_dir`` if given, else the package's models/ (share
    directory)."""
    from pathlib import Path

    from ..resources import model_path

    return Path(models_dir) / model if models_dir else model_path(model)


@lru_cache(maxsize=8)
def _predictor(path: str):
    from ..learning.inference import GridPredictor

    return GridPredictor(path, threads=1)


def one_hot_probabilities(classes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (classes == g.FREE).astype(np.float32), (classes == g.OCCUPIED).astype(np.float32)


def complete(
    m: Method,
    observed: np.ndarray,
    mapping: ConfidenceMapping,
    pose=None,
    truth: TruthRaster | None = None,
    models_dir: str = "",
) -> tuple[np.ndarray, np.ndarray]:
    """(predicted wire, free-confidence wire) of method ``m`` for one observed count grid."""
    observed = np.asarray(observed)
    if m.fill == "model":
        assert m.model is not None  # a model method names its file (Method.__post_init__)
        p = _predictor(str(model_file(m.model, models_dir))).predict(observed)
        classes, p_free, p_occ = p.classes, p.p_free, p.p_occupied
    else:
        if m.fill == "none":
            classes = g.counts_to_class(observed)
        elif m.fill == "nearest":
            from ..core.fill import nearest_known_fill

            classes = nearest_known_fill(g.counts_to_class(observed))
        else:
            if truth is None or pose is None:
                raise ValueError("the oracle needs the world's truth raster and the pose")
            classes = truth.local(pose)
        p_free, p_occ = one_hot_probabilities(classes)
        # the hybrid fills a model's abstentions; the other methods are what their names say
        mapping = dataclasses.replace(mapping, fill_abstentions=False)
    return complete_counts(observed, classes, p_free, p_occ, mapping)


def predicted_counts(observed: np.ndarray, predicted_wire: np.ndarray) -> np.ndarray:
    """The filled cells (unsensed, not left unknown) as counts for the memory map's predicted
    layer; 0 elsewhere. ``decode_counts`` maps a probability to the count of nearest log-odds."""
    filled = (np.asarray(observed) == 0) & (np.asarray(predicted_wire) != g.WIRE_UNKNOWN)
    out = np.zeros(observed.shape, dtype=g.COUNT_DTYPE)
    if filled.any():
        out[filled] = g.decode_counts(predicted_wire[filled])
    return out
