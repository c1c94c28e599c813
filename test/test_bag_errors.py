"""Bags the bag tools cannot use (no odometry, odometry that misses the scans, no scans): one
clear line each from bag-dataset and bag-eval, naming what is missing and what the bag has, before
any replay or ground truth is spent on them."""

from __future__ import annotations

import pytest

# --- bags the tools cannot use: one clear line each, before any work
# ------------------------------


def _variant(src, out, keep=None, shift_odom_s=0):
    from proxmap_ros.bag.io import BagReader, BagWriter, typestore

    store = typestore()
    with BagReader(src) as bag, BagWriter(out) as w:
        for m in bag.messages():
            if keep is not None and m.topic not in keep:
                continue
            if m.topic == "/odom" and shift_odom_s:
                odom = store.deserialize_cdr(m.data, m.msgtype)
                odom.header.stamp.sec += shift_odom_s
                w.write(
                    m.topic, m.msgtype, m.timestamp_ns, bytes(store.serialize_cdr(odom, m.msgtype))
                )
            else:
                w.write_message(m)
    return out


@pytest.mark.parametrize("case", ["no odometry", "odometry elsewhere", "no scans"])
def test_bags_the_tools_cannot_use_are_one_error_naming_what_is_missing_and_what_is_there(
    tmp_path, case, capsys
):
    import time

    from bag_world import SCAN_BAG

    from proxmap_ros.cli.main import main

    if case == "no odometry":
        bag = _variant(SCAN_BAG, tmp_path / "b", keep={"/scan", "/plan", "/tf_static"})
        want = [
            "no odometry (nav_msgs/msg/Odometry) and no /tf with base_link",
            "/scan (sensor_msgs/msg/LaserScan)",
            "/plan (nav_msgs/msg/Path)",
        ]
    elif case == "odometry elsewhere":
        bag = _variant(SCAN_BAG, tmp_path / "b", shift_odom_s=3600)
        want = [
            "odometry /odom poses (1700003600.000-",
            "cover none of the 100 scan stamps on /scan (1700000000.000-",
        ]
    else:
        bag = _variant(SCAN_BAG, tmp_path / "b", keep={"/odom", "/plan"})
        # neither of the mapper's inputs (a depth bag would do: test_depth_bags)
        want = [
            "has neither a sensor_msgs/msg/LaserScan topic nor a sensor_msgs/msg/Image with a "
            "sensor_msgs/msg/CameraInfo topic",
            "/odom (",
            "/plan (",
        ]
    for verb in (
        ["bag-dataset", bag, "--out", tmp_path / "ds"],
        ["bag-eval", bag, "--out", tmp_path / "ev"],
    ):
        t0 = time.monotonic()
        # in-process: the verbs' own error path, without a subprocess
        rc = main([str(a) for a in verb])
        err = capsys.readouterr().err
        last = err.strip().splitlines()[-1]
        assert rc == 2 and "Traceback" not in err, (verb[0], err[-1500:])
        assert last.startswith(f"proxmap {verb[0]}: error: ") and all(w in last for w in want), (
            verb[0],
            last,
        )
        assert not (tmp_path / "ds" / "train").exists() and not (tmp_path / "ev" / "demo").exists()
        assert time.monotonic() - t0 < 10  # refused before the replay and the ground truth
