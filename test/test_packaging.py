"""The package installs the ament_python way: colcon lays out what `ros2 run` and launch expect."""

from __future__ import annotations

import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from conftest import REPO

NODES = ("occupancy_mapper", "predictor", "speed_governor")
SKIP = shutil.ignore_patterns(".venv", ".git", "data", "out", "build", "install", "log", "runs",
                              "__pycache__", "*.egg-info", ".pytest_cache")


def test_package_xml_is_format_3_and_names_ros_dependencies():
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "proxmap_ros"
    deps = {e.text for e in root.iter("exec_depend")}
    for dep in ("rclpy", "nav_msgs", "sensor_msgs", "geometry_msgs", "std_msgs", "diagnostic_msgs"):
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
    result = subprocess.run([str(colcon), "build", "--base-paths", "src"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stdout + result.stderr
    prefix = tmp_path / "install" / "proxmap_ros"
    for exe in NODES + ("proxmap",):
        assert (prefix / "lib" / "proxmap_ros" / exe).is_file(), exe  # where `ros2 run` looks
    share = prefix / "share" / "proxmap_ros"
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "proxmap_ros").is_file()
    assert (share / "package.xml").is_file()
    for folder in ("launch", "config", "models"):
        shipped = sorted(p.name for p in (REPO / folder).iterdir()
                         if p.is_file() and p.suffix in (".py", ".yaml", ".pt", ".md", ".onnx"))
        installed = sorted(p.name for p in (share / folder).iterdir()) if (share / folder).is_dir() else []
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
