"""The package installs the ament_python way: colcon lays out what `ros2 run` and launch expect."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from conftest import REPO

NODES = ("occupancy_mapper", "predictor", "speed_governor")
SKIP = shutil.ignore_patterns(
    ".venv",
    ".git",
    "data",
    "out",
    "build",
    "install",
    "log",
    "runs",
    "__pycache__",
    "*.egg-info",
    ".pytest_cache",
)


def test_package_xml_is_format_3_and_names_ros_dependencies():
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "proxmap_ros"
    deps = {e.text for e in root.iter("exec_depend")}
    for dep in (
        "rclpy",
        "nav_msgs",
        "sensor_msgs",
        "geometry_msgs",
        "std_msgs",
        "diagnostic_msgs",
    ):
        assert dep in deps
    assert root.find("export/build_type").text == "ament_python"
    setup = (REPO / "setup.py").read_text()
    assert f'version="{root.findtext("version")}"' in setup


def test_colcon_build_installs_executables_and_share_files(tmp_path):
    colcon = Path(sys.executable).parent / "colcon"
    if not colcon.exists():
        pytest.fail("colcon is pinned in requirements.txt but not installed in this environment")
    src = tmp_path / "src" / "proxmap_ros"
    shutil.copytree(REPO, src, ignore=SKIP)
    result = subprocess.run(
        [str(colcon), "build", "--base-paths", "src"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    prefix = tmp_path / "install" / "proxmap_ros"
    for exe in NODES + ("proxmap",):
        assert (prefix / "lib" / "proxmap_ros" / exe).is_file(), exe  # where `ros2 run` looks
    share = prefix / "share" / "proxmap_ros"
    assert (
        prefix / "share" / "ament_index" / "resource_index" / "packages" / "proxmap_ros"
    ).is_file()
    assert (share / "package.xml").is_file()
    for folder in ("launch", "config", "models"):
        shipped = sorted(
            p.name
            for p in (REPO / folder).iterdir()
            if p.is_file() and p.suffix in (".py", ".yaml", ".pt", ".md", ".onnx")
        )
        installed = (
            sorted(p.name for p in (share / folder).iterdir()) if (share / folder).is_dir() else []
        )
        assert set(shipped) <= set(installed), (folder, shipped, installed)


def test_console_scripts_exist_in_the_venv():
    for exe in NODES + ("proxmap",):
        assert (Path(sys.executable).parent / exe).exists(), exe


def test_proxmap_cli_reports_bad_verbs_without_traceback():
    exe = str(Path(sys.executable).parent / "proxmap")
    ok = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and "replay" in ok.stdout
    bad = subprocess.run([exe, "no-such-verb"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


def test_ros_env_sets_what_a_jazzy_setup_sets():
    """`ros2 doctor` said "ROS_DISTRO is not set" on the pip install."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROS_")}
    out = subprocess.run(
        ["bash", "-c", f"source '{REPO}/scripts/ros_env.sh' && env"],
        capture_output=True,
        text=True,
        timeout=30,
        env=env,
    ).stdout
    values = dict(line.split("=", 1) for line in out.splitlines() if "=" in line)
    assert (values["ROS_DISTRO"], values["ROS_VERSION"], values["ROS_PYTHON_VERSION"]) == (
        "jazzy",
        "2",
        "3",
    )
    assert values["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_pip_install_puts_executables_where_ros2_run_looks(tmp_path):
    """`ros2 run proxmap_ros <node>` lists <prefix>/lib/proxmap_ros/; the editable install wrote
    only <prefix>/bin, so setup_env.sh links them (scripts/link_executables.py)."""
    assert "scripts/link_executables.py .venv" in (REPO / "scripts" / "setup_env.sh").read_text()
    prefix = tmp_path / "prefix"
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / "proxmap_ros"
    marker.parent.mkdir(parents=True)
    marker.touch()
    bin_dir = Path(sys.executable).parent
    for _ in range(2):  # idempotent: the second run replaces its own links
        run = subprocess.run(
            [
                sys.executable,
                str(REPO / "scripts" / "link_executables.py"),
                str(prefix),
                "--bin",
                str(bin_dir),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert run.returncode == 0, run.stderr
    # the lookup ros2run does: the package's prefix from the ament index, then lib/<package>/
    from ament_index_python.packages import get_package_prefix

    env_backup = os.environ.get("AMENT_PREFIX_PATH")
    os.environ["AMENT_PREFIX_PATH"] = str(prefix)
    try:
        lib = Path(get_package_prefix("proxmap_ros")) / "lib" / "proxmap_ros"
    finally:
        if env_backup is None:
            del os.environ["AMENT_PREFIX_PATH"]
        else:
            os.environ["AMENT_PREFIX_PATH"] = env_backup
    found = sorted(p.name for p in lib.iterdir() if p.is_file() and os.access(p, os.X_OK))
    assert found == sorted(NODES + ("sim_robot", "proxmap"))  # every console script of setup.py
    ok = subprocess.run(
        [str(lib / "proxmap"), "--help"], capture_output=True, text=True, timeout=60
    )
    assert ok.returncode == 0 and "replay" in ok.stdout
