"""Simulator: worlds, ray casting against hand-computed geometry, free space, the three views."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proxmap_ros.core import grid as g
from proxmap_ros.sim.collect import (
    CollectionParams,
    RoomContext,
    collect_room_yaw,
    occupied_fraction,
    view_counts,
)
from proxmap_ros.sim.freespace import free_space_map, largest_component
from proxmap_ros.sim.render import NO_NOISE, CameraSpec, LaserSpec, Renderer, SensorNoise
from proxmap_ros.sim.world import (
    LIVING_TEST_ROOMS,
    LIVING_TRAIN_ROOMS,
    LIVING_VAL_ROOMS,
    WorldError,
    make_world,
    split_rooms,
    world_from_primitives,
)

ODD = CameraSpec(161, 161, 90.0)  # an odd size has a pixel on the optical axis


def centre_column_ray(spec: CameraSpec, v: int) -> float:
    """yn of image row v: the ray of that row is (1, 0, -yn) in the body frame."""
    fx, fy, cx, cy = spec.intrinsics()
    return (v - cy) / fy


# --- worlds -----------------------------------------------------------------------------------


def test_same_room_same_world_and_rooms_differ():
    a, b = make_world("living", 7), make_world("living", 7)
    assert a.digest() == b.digest()
    np.testing.assert_array_equal(a.boxes, b.boxes)
    assert make_world("living", 8).digest() != a.digest()
    assert make_world("living", 7, seed=1).digest() != a.digest()
    assert make_world("apartment", 2).digest() == make_world("apartment", 2).digest()


def test_worlds_are_furnished_rooms():
    for room in (0, 13, 29):
        w = make_world("living", room)
        x0, y0, x1, y1 = w.bounds
        assert 4.0 - 1e-9 <= x1 - x0 <= 9.0 and 4.0 - 1e-9 <= y1 - y0 <= 9.0
        assert "wall" in w.box_kinds and "sofa_seat" in w.box_kinds
        assert len(w.furniture) >= 5
        # every primitive is within floor and ceiling
        assert (w.boxes[:, 5] >= 0).all() and (w.boxes[:, 6] <= w.ceiling + 1e-9).all()
    flat = make_world("apartment", 0)
    assert flat.noisy and len(flat.floor_rects) > 4  # several rooms, corridor and doorways


def test_unknown_rooms_and_splits_are_refused():
    with pytest.raises(WorldError):
        make_world("living", 30)
    with pytest.raises(WorldError):
        make_world("kitchen", 0)
    with pytest.raises(WorldError, match="test only"):
        split_rooms("apartment", "train")


def test_split_is_by_room_and_follows_the_paper():
    assert set(LIVING_TRAIN_ROOMS) | set(LIVING_VAL_ROOMS) == set(range(20))
    assert not set(LIVING_TRAIN_ROOMS) & set(LIVING_VAL_ROOMS)
    assert set(LIVING_TEST_ROOMS) == set(range(20, 30))
    assert split_rooms("living", "val") == LIVING_VAL_ROOMS


# --- the renderer against hand-computed geometry ---------------------------------------------

BOX = (3.0, 0.0, 0.0, 0.5, 1.0, 0.0, 1.0)  # x in [2.5, 3.5], y in [-1, 1], z in [0, 1]


def test_depth_of_a_box_face_floor_and_ceiling():
    r = Renderer(world_from_primitives(boxes=[BOX]))
    depth = r.depth_image((0.0, 0.0, 0.0), spec=ODD)
    fx, fy, cx, cy = ODD.intrinsics()
    assert (fx, cx, cy) == pytest.approx((80.5, 80.0, 80.0))  # 90 degrees over 161 pixels
    same, k = r.depth_frame((0.0, 0.0, 0.0), spec=ODD)
    assert k == [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0] and same.tobytes() == depth.tobytes()
    assert depth[80, 80] == pytest.approx(2.5, abs=1e-5)  # the optical axis meets the face
    for v in range(0, 161, 8):
        yn = centre_column_ray(ODD, v)
        z_at_face = 0.5 - yn * 2.5  # height of the row's ray at x = 2.5
        if 0.0 <= z_at_face <= 1.0:
            expected = 2.5  # optical z of any point on the face x = 2.5
        elif yn > 0:
            expected = 0.5 / yn  # floor before the face
        else:
            expected = (2.5 - 0.5) / -yn  # ceiling above the box
        assert depth[v, 80] == pytest.approx(expected, rel=1e-5), v
    # the face is 2 m wide: columns whose ray meets x = 2.5 beyond |y| = 1 miss it
    u_edge = [u for u in range(161) if abs((u - cx) / fx * 2.5) <= 1.0]
    assert depth[80, u_edge[0]] == pytest.approx(2.5, abs=1e-5)
    assert depth[80, u_edge[0] - 1] > 2.5


def test_depth_of_a_turned_box_and_a_cylinder():
    turned = Renderer(world_from_primitives(boxes=[(3.0, 0.0, math.pi / 4, 0.5, 0.5, 0.0, 1.0)]))
    assert turned.depth_image((0, 0, 0), spec=ODD)[80, 80] == pytest.approx(
        3.0 - 0.5 * math.sqrt(2), abs=1e-5
    )
    r = 0.5
    cyl = Renderer(world_from_primitives(cylinders=[(3.0, 0.0, r, 0.0, 1.0)]))
    depth = cyl.depth_image((0, 0, 0), spec=ODD)
    fx, fy, cx, cy = ODD.intrinsics()
    for u in (80, 84, 88):
        xn = (u - cx) / fx
        a = 1 + xn * xn
        expected = (6 - math.sqrt(36 - 4 * a * (9 - r * r))) / (2 * a)  # (s-3)^2 + (xn s)^2 = r^2
        assert depth[80, u] == pytest.approx(expected, rel=1e-6)


def test_tilted_camera_sees_the_floor_where_trigonometry_says():
    r = Renderer(world_from_primitives())
    depth = r.depth_image((0, 0, 0), camera_pose=(0, 0, 1.5, 0, math.radians(30), 0), spec=ODD)
    # 3 m along the axis
    assert depth[80, 80] == pytest.approx(1.5 / math.sin(math.radians(30)), rel=1e-6)
    # the general (tilted) path agrees with the column path on a level camera
    world = make_world("living", 3)
    rr = Renderer(world)
    level = rr.depth_image((3.0, 3.0, 0.7))
    almost = rr.depth_image((3.0, 3.0, 0.7), camera_pose=(0, 0, 0.5, 0, 1e-9, 0))
    np.testing.assert_allclose(level, almost, atol=1e-4)


def test_laser_ranges_to_a_cylinder_and_a_table_seen_as_legs():
    d, rad = 3.0, 0.4
    r = Renderer(world_from_primitives(cylinders=[(d, 0.0, rad, 0.0, 1.0)]))
    spec = LaserSpec(fov_deg=20.0, beams=21, range_max=8.0, height=0.3)
    ranges = r.laser_scan((0, 0, 0), spec=spec)
    for k, th in enumerate(spec.angles()):
        if d * abs(math.sin(th)) < rad:
            assert ranges[k] == pytest.approx(
                d * math.cos(th) - math.sqrt(rad**2 - (d * math.sin(th)) ** 2), abs=1e-5
            )
        else:
            assert ranges[k] == np.inf  # nothing within range_max
    # a table top at 0.7-0.75 m on two legs: the laser at 0.3 m passes under the top
    table = Renderer(
        world_from_primitives(
            boxes=[(2.0, 0.0, 0.0, 0.4, 0.8, 0.7, 0.75), (1.65, 0.75, 0.0, 0.02, 0.02, 0.0, 0.7)]
        )
    )
    scan = table.laser_scan((0, 0, 0), spec=LaserSpec(fov_deg=90, beams=91, height=0.3))
    assert scan[45] == np.inf
    hit = np.isfinite(scan)
    assert 0 < hit.sum() <= 3  # only the leg
    assert np.all(scan[hit] < 2.0)


def test_noise_is_seeded_and_makes_dropouts():
    r = Renderer(make_world("living", 2))
    noise = SensorNoise()
    a = r.depth_image((2, 2, 0.3), noise=noise, rng=np.random.default_rng(5))
    b = r.depth_image((2, 2, 0.3), noise=noise, rng=np.random.default_rng(5))
    clean = r.depth_image((2, 2, 0.3))
    np.testing.assert_array_equal(a, b)
    assert 0.005 < np.isnan(a).mean() < 0.2 and not np.isnan(clean).any()
    assert r.depth_image((2, 2, 0.3), noise=NO_NOISE).tobytes() == clean.tobytes()


# --- free space ------------------------------------------------------------------------------


def test_free_space_map_of_a_walled_room_with_a_box():
    walls = [
        (2.0, -0.1, 0.0, 2.2, 0.1, 0.0, 2.5),
        (2.0, 4.1, 0.0, 2.2, 0.1, 0.0, 2.5),
        (-0.1, 2.0, 0.0, 0.1, 2.2, 0.0, 2.5),
        (4.1, 2.0, 0.0, 0.1, 2.2, 0.0, 2.5),
    ]
    crate = (2.0, 2.0, 0.0, 0.5, 0.5, 0.0, 0.4)
    shelf_above = (1.0, 1.0, 0.0, 0.3, 0.3, 1.5, 1.8)  # above the robot: no obstacle
    w = world_from_primitives(
        boxes=walls + [crate, shelf_above], floor_rects=[(0.0, 0.0, 4.0, 4.0)]
    )
    fm = free_space_map(w, robot_radius=0.25, resolution=0.05)
    assert fm.is_free(1.0, 1.0) and fm.is_free(3.5, 3.5)
    assert not fm.is_free(0.2, 2.0)  # closer than the radius to a wall
    assert not fm.is_free(2.0, 2.0) and not fm.is_free(2.0, 2.7)  # in / next to the crate
    assert fm.is_free(2.0, 2.8)
    assert not fm.is_free(-1.0, 2.0)  # outside the floor
    assert fm.free.mean() == pytest.approx(
        ((4 - 0.5) ** 2 - 1.5**2 + (4 - math.pi) * 0.25**2) / 16, abs=0.03
    )


def test_largest_component_drops_unreachable_pockets():
    mask = np.zeros((10, 10), dtype=bool)
    mask[0:6, 0:6] = True
    mask[8:10, 8:10] = True
    comp = largest_component(mask)
    assert comp.sum() == 36 and not comp[9, 9]


# --- the three views, the fusion rule and the filter ------------------------------------------


def test_side_camera_poses():
    left, right = CollectionParams().side_poses()
    assert left == pytest.approx((0.0, 0.3, math.radians(30)))
    assert right == pytest.approx((0.0, -0.3, -math.radians(30)))
    left_in, right_in = CollectionParams(side_outward=False).side_poses()
    assert left_in[2] == pytest.approx(-math.radians(30)) and right_in[2] == pytest.approx(
        math.radians(30)
    )


def _context(world, positions, params):
    return RoomContext(
        world,
        Renderer(world),
        free_space_map(world, params.robot_radius),
        np.asarray(positions, dtype=np.float64),
        np.radians([0.0]),
    )


def test_only_the_left_camera_sees_an_obstacle_left_ahead_and_the_target_keeps_it():
    # base_link (1.0, 2.0): 63 degrees left of Cam_Center's axis (outside its 45 degree half FoV),
    # 29 degrees left of Cam_Left's (at y = 0.3, turned 30 degrees left)
    pillar = (1.0, 2.0, 0.0, 0.1, 0.1, 0.0, 0.8)
    w = world_from_primitives(boxes=[pillar])
    params = CollectionParams()
    inp, views = view_counts(
        Renderer(w), (0.0, 0.0, 0.0), params, NO_NOISE, np.random.default_rng(0)
    )
    geo = g.PROXIMAL_GRID
    i, j, _ = geo.world_to_cell(np.array([0.9, 1.0, 1.1]), np.array([1.9, 1.9, 1.9]))
    near = (slice(i.min() - 2, i.max() + 3), slice(j.min() - 3, j.max() + 3))
    occupied = lambda c: (g.counts_to_class(c)[near] == g.OCCUPIED).any()  # noqa: E731
    assert not occupied(inp) and not occupied(views[2])
    assert occupied(views[1])
    target = g.fuse_views(*views)
    assert occupied(target)
    # and an obstacle mirrored to the right is the right camera's
    w2 = world_from_primitives(boxes=[(1.0, -2.0, 0.0, 0.1, 0.1, 0.0, 0.8)])
    _, views2 = view_counts(
        Renderer(w2), (0.0, 0.0, 0.0), params, NO_NOISE, np.random.default_rng(0)
    )
    i2, j2, _ = geo.world_to_cell(np.array([0.9, 1.1]), np.array([-1.9, -1.9]))
    near2 = (slice(i2.min() - 2, i2.max() + 3), slice(j2.min() - 3, j2.max() + 3))
    assert (g.counts_to_class(views2[2])[near2] == g.OCCUPIED).any()
    assert not (g.counts_to_class(views2[1])[near2] == g.OCCUPIED).any()


def test_views_are_expressed_in_the_centre_base_link():
    """Turning the robot and the world together changes nothing: the maps are robot-relative."""
    params = CollectionParams()
    boxes = [(2.0, 0.5, 0.3, 0.3, 0.2, 0.0, 0.6), (3.0, -1.0, 0.0, 0.2, 0.6, 0.0, 1.0)]
    a_in, a_views = view_counts(
        Renderer(world_from_primitives(boxes=boxes)), (0, 0, 0), params, NO_NOISE, None
    )
    yaw = math.radians(90)
    # rotate 90 deg, shift (1, 2)
    moved = [(-b[1] + 1.0, b[0] + 2.0, b[2] + yaw) + b[3:] for b in boxes]
    b_in, b_views = view_counts(
        Renderer(world_from_primitives(boxes=moved)), (1.0, 2.0, yaw), params, NO_NOISE, None
    )
    for a, b in zip(a_views, b_views):
        assert (a != b).mean() < 0.002  # equal up to float rounding at cell borders


def test_occupied_filter_drops_a_robot_facing_a_wall():
    # the end of a 1.2 m wide dead end, 0.4 m ahead: every view sees mostly wall
    dead_end = [
        (0.45, 0.0, 0.0, 0.05, 3.0, 0.0, 2.5),
        (0.0, 0.6, 0.0, 1.0, 0.05, 0.0, 2.5),
        (0.0, -0.6, 0.0, 1.0, 0.05, 0.0, 2.5),
    ]
    params = CollectionParams(sides_must_be_free=False, robot_radius=0.0)
    w = world_from_primitives(boxes=dead_end, floor_rects=[(-3.0, -3.0, 0.3, 3.0)])
    out = collect_room_yaw("custom", 0, 0, params, _context(w, [(0.0, 0.0)], params))
    assert out["stats"]["too_occupied"] == 1 and out["arrays"] is None
    open_room = world_from_primitives(boxes=[(3.0, 0.0, 0.0, 0.05, 3.0, 0.0, 2.5)])
    out = collect_room_yaw("custom", 0, 0, params, _context(open_room, [(0.0, 0.0)], params))
    assert out["stats"]["kept"] == 1
    frac = out["arrays"]["occupied_fraction"][0]
    assert frac == pytest.approx(occupied_fraction(out["arrays"]["targets"][0]))
    assert frac < 0.2
    # a limit below that fraction drops it
    strict = CollectionParams(
        sides_must_be_free=False, robot_radius=0.0, max_occupied_fraction=frac * 0.9
    )
    out = collect_room_yaw("custom", 0, 0, strict, _context(open_room, [(0.0, 0.0)], strict))
    assert out["stats"]["too_occupied"] == 1


def test_laser_and_wei_pairs():
    w = make_world("living", 4)
    pose = (2.0, 2.0, 0.5)
    laser = CollectionParams(sensor="laser")
    inp, views = view_counts(Renderer(w), pose, laser, NO_NOISE, None)
    assert len(views) == 3 and (inp < 0).any() and (inp > 0).any()
    wei = CollectionParams(sensor="wei")
    low, wviews = view_counts(Renderer(w), pose, wei, NO_NOISE, None)
    assert len(wviews) == 2 and low is wviews[0]
    # the higher camera sees further: the fused target knows more cells than the input
    assert (g.fuse_views(*wviews) != 0).sum() > (low != 0).sum()
