"""The live frames path a robot with a full ROS install runs, on the pip install too.

tf2_msgs is generated into the venv at set-up (scripts/build_interfaces.py), so the replay
publishes the bundled bag's /tf_static (transient local, as tf2's static broadcaster does) and a
mapper started with no mount parameters takes its laser mount from it.
"""

from __future__ import annotations

import subprocess

from conftest import REPO, executable, spin_until
from diagnostic_msgs.msg import DiagnosticArray


def test_a_mapper_without_mount_parameters_takes_its_mount_from_the_live_tf_static(
    start_node, ros_node
):
    mapper = start_node("occupancy_mapper", params={"input": "scan"})
    seen: dict[str, str] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == "occupancy_mapper":
                seen.update({kv.key: kv.value for kv in status.values})

    ros_node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 20)
    replay = subprocess.run(
        [
            executable("proxmap"),
            "replay",
            str(REPO / "bags" / "sim_living_scan"),
            "--rate",
            "2",
            "--wait",
            "/scan",
            "--timeout",
            "60",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert replay.returncode == 0, replay.stderr[-2000:]
    assert "not published" not in replay.stdout  # /tf and /tf_static go out too
    assert spin_until(ros_node, lambda: seen.get("mount", "").startswith("tf_static"), 15.0), seen
    assert seen["tf_static"] == "subscribed"
    assert seen["mount"] == "tf_static base_link -> laser"
    log = mapper.stop()
    assert "are the defaults" not in log, log[-2000:]
