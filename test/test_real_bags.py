"""Real robots' bags: /tf that cannot be published, damaged files, trustworthy recordings, mounts
from /tf_static. The Intel Lab bag (real laser drive) is used where present, as a slice."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO, spin_until

from proxmap_ros.bag.io import BagError, BagReader, BagWriter
from proxmap_ros.bag.mcap_storage import verify_mcap
from proxmap_ros.core import grid as g
from proxmap_ros.core.depth import DepthCameraModel
from proxmap_ros.core.laser import LaserModel, scan_to_counts
from proxmap_ros.core.tf_tree import (
    MountResolver,
    StaticTransform,
    StaticTree,
    camera_mount,
    flip_scan,
    laser_mount,
)
from proxmap_ros.core.transforms import BODY_FROM_OPTICAL, pose_matrix

INTEL = REPO.parent / "shared" / "data" / "intel_lab" / "intel"
needs_intel = pytest.mark.skipif(
    not (INTEL / "metadata.yaml").is_file(), reason="Intel Lab bag not present"
)


def scan_slice(source, out, scans: int):
    """The first ``scans`` scans of bag ``source`` with everything logged before them
    (/tf_static included), as a bag of its own: its topics and types, a few seconds to replay."""
    with BagReader(source) as bag, BagWriter(out) as w:
        seen = 0
        for m in bag.messages():
            if m.topic == "/scan":
                seen += 1
                if seen > scans:
                    break
            w.write_message(m)
    return out


def intel_slice(out, scans: int):
    """The first ``scans`` scans of the Intel bag (``scan_slice``)."""
    return scan_slice(INTEL, out, scans)


def _proxmap(*args, timeout=240):
    proc = subprocess.run(
        [sys.executable, "-m", "proxmap_ros.cli.main", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
    )
    return proc.returncode, proc.stdout, proc.stderr


# --- recordings carry CRCs and zstd chunks ------------------------------------------------------


def _string_bag(path, n=3000):
    from proxmap_ros.bag.io import typestore

    ts = typestore()
    cls = ts.types["std_msgs/msg/String"]
    with BagWriter(path) as w:
        for i in range(n):
            data = ts.serialize_cdr(cls(data=f"grid {i % 7} " * 20), "std_msgs/msg/String")
            w.write("/s", "std_msgs/msg/String", 1000 + i, data)
    return path, next(path.glob("*.mcap"))


def test_written_bags_have_crcs_and_compressed_chunks_and_a_flipped_byte_is_caught(tmp_path):
    from mcap.reader import make_reader

    bag, mcap = _string_bag(tmp_path / "b")
    verify_mcap(mcap)
    with open(mcap, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        assert sum(1 for _ in reader.iter_messages()) == 3000
    # each message holds 160+ bytes of text: zstd shows
    assert mcap.stat().st_size < 3000 * 160 / 4
    data = mcap.read_bytes()
    from mcap.records import Chunk, Footer
    from mcap.stream_reader import StreamReader

    records = list(StreamReader(str(mcap)).records)
    assert all(r.uncompressed_crc != 0 for r in records if isinstance(r, Chunk))
    assert next(r for r in records if isinstance(r, Footer)).summary_crc != 0

    chunk_byte = data.index(b"\x06") + 200  # inside the first chunk's compressed records
    for where in (chunk_byte, len(data) - 60):  # a chunk, then the summary
        bad = bytearray(data)
        bad[where] ^= 0x40
        mcap.write_bytes(bytes(bad))
        with pytest.raises(ValueError):
            verify_mcap(mcap)
        with pytest.raises(BagError, match="damaged|CRC|corrupt"):
            with BagReader(bag) as r:
                sum(1 for _ in r.messages())
    mcap.write_bytes(data)


def test_a_failed_recording_leaves_no_partial_bag(tmp_path):
    with pytest.raises(RuntimeError):
        with BagWriter(tmp_path / "out") as w:
            w.write("/s", "std_msgs/msg/String", 1, b"\x00\x01\x00\x00\x01\x00\x00\x00\x00")
            raise RuntimeError("the replay failed")
    assert not (tmp_path / "out").exists()


# --- static tree and mounts (pure) ----------------------------------------------------------


def test_mounts_compose_through_the_static_tree_and_match_the_sensor_models():
    camera_link = pose_matrix(0.2, -0.05, 1.35, 0.0, math.radians(15.0), math.radians(3.0))
    optical = np.eye(4)
    optical[:3, :3] = BODY_FROM_OPTICAL  # camera_link -> optical: the REP-103 rotation
    tree = StaticTree(
        [
            StaticTransform("base_link", "camera_link", camera_link),
            StaticTransform("/camera_link", "camera_depth_optical_frame", optical),
            StaticTransform("base_link", "laser", pose_matrix(0.3, 0.1, 0.2, yaw=0.5)),
        ]
    )
    mount = camera_mount(tree.lookup("base_link", "camera_depth_optical_frame"))
    assert mount["z"] == pytest.approx(1.35) and mount["pitch"] == pytest.approx(
        math.radians(15.0)
    )
    assert mount["yaw"] == pytest.approx(math.radians(3.0)) and abs(mount["roll"]) < 1e-9
    model = DepthCameraModel(**mount)
    np.testing.assert_allclose(
        model.base_from_optical(),
        tree.lookup("base_link", "camera_depth_optical_frame"),
        atol=1e-9,
    )
    lm = laser_mount(tree.lookup("base_link", "laser"))
    assert (lm.x, lm.y, lm.yaw, lm.upside_down) == (
        pytest.approx(0.3),
        pytest.approx(0.1),
        pytest.approx(0.5),
        False,
    )
    assert (
        tree.lookup("laser", "camera_link") is not None
        and tree.lookup("base_link", "nowhere") is None
    )


def test_an_upside_down_laser_maps_like_the_same_scan_from_a_level_one():
    ranges = np.linspace(1.0, 3.0, 91)
    flipped = laser_mount(pose_matrix(roll=math.pi))
    assert flipped.upside_down
    r, a0, a1 = flip_scan(ranges, -math.pi / 4, math.pi / 180)
    # a beam at +a in the flipped laser is at -a on the robot: the mirrored scan
    expected = scan_to_counts(
        ranges[::-1], -math.pi / 4, math.pi / 4, math.pi / 180, 0.05, 10.0, LaserModel()
    )
    np.testing.assert_array_equal(
        scan_to_counts(r, a0, a1, math.pi / 180, 0.05, 10.0, LaserModel()), expected
    )


def test_unknown_frames_with_default_mounts_are_a_problem_and_known_ones_are_not():
    resolver = MountResolver("base_link", LaserModel(), "laser", parameters_are_defaults=True)
    assert "no transform" in resolver.resolve("laser").problem
    assert resolver.resolve("base_link").problem is None
    resolver.add([StaticTransform("base_link", "laser", pose_matrix(0.4, 0.0, 0.2, yaw=0.1))])
    mount = resolver.resolve("laser")
    assert (
        mount.problem is None
        and mount.model.x == pytest.approx(0.4)
        and "tf_static" in mount.source
    )
    custom = MountResolver("base_link", LaserModel(x=0.2), "laser", parameters_are_defaults=False)
    assert custom.resolve("laser").problem is None and custom.resolve("laser").model.x == 0.2


def test_a_live_node_waits_for_a_late_tf_static_before_it_warns():
    """/tf_static can match after the scan topic: a mount that arrives in time is no problem."""
    resolver = MountResolver("base_link", LaserModel(), "laser", parameters_are_defaults=True)
    early = resolver.resolve_live("laser", now_s=10.0, patience_s=2.0)
    assert early.problem is None and "waiting for /tf_static" in early.source
    assert early.model == LaserModel()  # the grid uses the parameters meanwhile
    resolver.add([StaticTransform("base_link", "laser", pose_matrix(0.4, 0.0, 0.2))])
    arrived = resolver.resolve_live("laser", now_s=11.0, patience_s=2.0)
    assert arrived.problem is None and arrived.model.x == pytest.approx(0.4)
    # a frame that never gets a transform is a problem once the patience is spent
    assert resolver.resolve_live("lidar", now_s=20.0, patience_s=2.0).problem is None
    late = resolver.resolve_live("lidar", now_s=22.0, patience_s=2.0)
    assert "no transform" in late.problem


# --- the mapper node honours frame_id ---------------------------------------------------------


def test_the_mapper_takes_the_mount_from_static_transforms_and_flags_unknown_frames(
    context, ros_node
):
    import rclpy.executors
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import OccupancyGrid
    from sensor_msgs.msg import LaserScan

    from proxmap_ros.bag.replay import spinning
    from proxmap_ros.nodes.occupancy_mapper import OccupancyMapperNode
    from proxmap_ros.ros.grid_msgs import grid_from_msg

    ns = f"/mount_test_{id(context)}"
    mapper = OccupancyMapperNode(
        namespace=ns,
        context=context,
        input="scan",
        parameter_overrides={"qos.scan.reliability": "reliable"},
    )
    mapper.add_static_transforms(
        [StaticTransform("base_link", "front_laser", pose_matrix(0.5, 0.2, 0.3, yaw=0.3))]
    )
    grids, diags = {}, []
    ros_node.create_subscription(
        OccupancyGrid,
        f"{ns}/proxmap/observed",
        lambda m: grids.__setitem__(m.header.stamp.sec, m),
        10,
    )
    ros_node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
    pub = ros_node.create_publisher(LaserScan, f"{ns}/scan", 10)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(mapper)
    with spinning(executor):
        assert spin_until(ros_node, lambda: pub.get_subscription_count() > 0, 10)
        for sec, frame in ((1, "front_laser"), (2, "laser_nobody_knows")):
            scan = LaserScan()
            scan.header.stamp.sec, scan.header.frame_id = sec, frame
            scan.angle_min, scan.angle_increment = -math.pi / 2, math.radians(1.0)
            scan.angle_max = scan.angle_min + 180 * scan.angle_increment
            scan.range_min, scan.range_max = 0.05, 20.0
            scan.ranges = [2.0] * 181
            sent = scan
            pub.publish(scan)
            assert spin_until(ros_node, lambda: sec in grids, 10)
        assert spin_until(
            ros_node,
            lambda: any(
                "no transform" in kv.value
                for d in diags
                for s in d.status
                if s.name.endswith("occupancy_mapper")
                for kv in s.values
                if kv.key == "mount"
            ),
            5,
        )
    used = mapper.mounts.resolve("front_laser").model
    mapper.destroy_node()
    assert (used.x, used.y, used.yaw) == (
        pytest.approx(0.5),
        pytest.approx(0.2),
        pytest.approx(0.3),
    )
    # the wire holds float32: the node sees the angles rounded (a beam at -pi/2 grazes column 0)
    fields = (
        sent.ranges,
        *(
            float(np.float32(v))
            for v in (
                sent.angle_min,
                sent.angle_max,
                sent.angle_increment,
                sent.range_min,
                sent.range_max,
            )
        ),
    )
    mounted = scan_to_counts(*fields, used)
    default = scan_to_counts(*fields, LaserModel())
    np.testing.assert_array_equal(g.decode_counts(grid_from_msg(grids[1])[0]), mounted)
    np.testing.assert_array_equal(g.decode_counts(grid_from_msg(grids[2])[0]), default)
    assert not np.array_equal(mounted, default)


# --- the Intel bag through the demo: /tf left out, mount from /tf_static, corrupt copies -------


@needs_intel
def test_a_real_bag_with_tf_replays_through_the_demo_with_its_mount_from_tf_static(tmp_path):
    bag = intel_slice(tmp_path / "intel30", 30)
    rc, out, err = _proxmap(
        "demo",
        "--bag",
        bag,
        "--input",
        "scan",
        "--out",
        tmp_path / "demo",
        "--skip",
        "predictor",
        "speed_governor",
    )
    assert rc == 0, err[-2000:]
    # /tf and /tf_static go over the graph now (tf2_msgs generated at set-up), and the mapper
    # takes its mount from the live, transient-local /tf_static
    assert "not published" not in out
    assert "mount:   tf_static base_link -> laser" in out
    assert "/proxmap/observed 30" in out


@needs_intel
def test_a_corrupt_bag_is_one_line_exit_2_and_leaves_no_output_bag(tmp_path):
    bag = tmp_path / "corrupt"
    bag.mkdir()
    (bag / "metadata.yaml").write_bytes((INTEL / "metadata.yaml").read_bytes())
    data = bytearray((INTEL / "intel.mcap").read_bytes())
    rng = np.random.default_rng(0)
    a, b = len(data) // 3, 2 * len(data) // 3  # start and end (header, summary) stay valid
    data[a:b] = rng.integers(0, 256, b - a, dtype=np.uint8).tobytes()
    (bag / "intel.mcap").write_bytes(bytes(data))
    rc, out, err = _proxmap(
        "demo",
        "--bag",
        bag,
        "--input",
        "scan",
        "--out",
        tmp_path / "demo",
        "--skip",
        "predictor",
        "speed_governor",
    )
    assert rc == 2, (out[-1000:], err[-2000:])
    last = err.strip().splitlines()[-1]
    assert last.startswith("proxmap demo: error: bag") and "damaged" in last, err[-2000:]
    assert "Traceback" not in err
    assert not (tmp_path / "demo" / "grids").exists()


def test_a_bag_without_the_sensor_topic_names_what_it_has(tmp_path):
    bag, _ = _string_bag(tmp_path / "nosensor", n=5)
    rc, _, err = _proxmap(
        "demo",
        "--bag",
        bag,
        "--input",
        "scan",
        "--out",
        tmp_path / "demo",
        "--skip",
        "predictor",
        "speed_governor",
    )
    assert rc == 2 and "no sensor_msgs/msg/LaserScan topic" in err and "/s (String)" in err, err
