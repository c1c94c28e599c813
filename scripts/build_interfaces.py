"""Build the interface packages that have no pip wheel (interfaces/*) into the venv.

tf2_msgs and nav2_msgs are not published as wheels, but the rosidl generators and ament_cmake
are. This configures, builds and installs each package of interfaces/ with cmake, the prefix
being the venv itself, as the message wheels are installed: the Python module lands in its
site-packages, the typesupport libraries in <venv>/lib (on the library path the rclpy wheel's
bootstrapper sets) and the ament index entry in <venv>/share (on AMENT_PREFIX_PATH).

    python scripts/build_interfaces.py [VENV]

VENV defaults to the running interpreter's prefix (sys.prefix). Run with the venv's python.

- Idempotent: a stamp per package (a hash of its sources and of this script) makes a second run
  cost nothing; a changed source reinstalls, removing what the last install put there first.
- A package that a ROS install already provides (found on AMENT_PREFIX_PATH or importable from
  outside the venv, as in a colcon workspace over /opt/ros/jazzy) is not built: that one is used.
- The wheels' cmake exports were made on their build host and name its Python's include
  directories (/opt/python/...); cmake refuses an imported target whose include directory does
  not exist, so those paths are rewritten in place to this venv's before building.
- Without the tools (cmake, a C and C++ compiler, Python.h) it warns and exits 0: the package
  runs without these messages (it says so where it would use them).

Exit status: 0 when each package is built, up to date, provided, or the tools are missing;
1 when a build failed (its log is kept in <venv>/.interfaces/).
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SOURCES = REPO / "interfaces"
# the build host's interpreter, as it appears in the wheels' cmake exports
BUILD_HOST_PYTHON = re.compile(
    r"/opt/python/cp3\d+-cp3\d+/(include/python3\.\d+|lib/python3\.\d+/site-packages)"
)


class BuildError(RuntimeError):
    """A package failed to configure, build or install."""


def packages() -> list[Path]:
    return sorted(p.parent for p in SOURCES.glob("*/package.xml"))


def source_hash(package: Path) -> str:
    digest = hashlib.sha256(Path(__file__).read_bytes())
    digest.update(sys.version.encode())
    for path in sorted(package.rglob("*")):
        if path.is_file():
            digest.update(str(path.relative_to(package)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def within(path: Path, prefix: Path) -> bool:
    return path.resolve().is_relative_to(prefix.resolve())


def provided_elsewhere(name: str, venv: Path) -> str | None:
    """Where a ROS install outside the venv provides the package, or None."""
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        marker = Path(prefix, "share", "ament_index", "resource_index", "packages", name)
        if marker.is_file() and not within(Path(prefix), venv):
            return prefix
    spec = importlib.util.find_spec(name)
    if spec is not None and spec.origin and not within(Path(spec.origin), venv):
        return str(Path(spec.origin).parent)
    return None


def missing_tools() -> list[str]:
    missing = [tool for tool in ("cmake", "cc", "c++", "make") if shutil.which(tool) is None]
    header = Path(sysconfig.get_paths()["include"], "Python.h")
    if not header.is_file():
        missing.append(f"{header} (the Python development headers)")
    return missing


def site_packages(venv: Path) -> Path:
    version = f"python{sys.version_info.major}.{sys.version_info.minor}"
    return venv / "lib" / version / "site-packages"


def rewrite_build_host_paths(venv: Path) -> int:
    """Point the wheels' cmake exports at this interpreter; returns the files changed."""
    include = sysconfig.get_paths()["include"]
    purelib = str(site_packages(venv))

    def local(match: re.Match[str]) -> str:
        return include if match.group(1).startswith("include/") else purelib

    changed = 0
    for path in (venv / "share").glob("*/cmake/*.cmake"):
        text = path.read_text()
        if "/opt/python/" not in text:
            continue
        new = BUILD_HOST_PYTHON.sub(local, text)
        if new != text:
            path.write_text(new)
            changed += 1
    return changed


def uninstall(manifest: Path) -> None:
    """Remove what the previous install of a package put into the venv."""
    if not manifest.is_file():
        return
    for line in manifest.read_text().splitlines():
        path = Path(line)
        if line and (path.is_file() or path.is_symlink()):
            path.unlink()
    manifest.unlink()


def build(package: Path, venv: Path, state: Path) -> None:
    """Configure, build and install one package with cmake into the venv."""
    log_path = state / f"{package.name}.log"
    env = {
        **os.environ,
        # build against the venv's wheels only, whatever ROS install the shell has sourced
        "AMENT_PREFIX_PATH": str(venv),
        "CMAKE_PREFIX_PATH": str(venv),
    }
    with tempfile.TemporaryDirectory(prefix=f"{package.name}-", dir=state) as build_dir:
        steps = [
            [
                "cmake",
                "-S",
                str(package),
                "-B",
                build_dir,
                f"-DCMAKE_INSTALL_PREFIX={venv}",
                f"-DCMAKE_PREFIX_PATH={venv}",
                f"-DPython3_EXECUTABLE={venv / 'bin' / 'python'}",
                "-DCMAKE_BUILD_TYPE=Release",
                "-DBUILD_TESTING=OFF",
            ],
            ["cmake", "--build", build_dir, "--parallel", str(os.cpu_count() or 1)],
            ["cmake", "--install", build_dir],
        ]
        with log_path.open("w") as log:
            for step in steps:
                log.write(f"$ {' '.join(step)}\n")
                log.flush()
                done = subprocess.run(step, stdout=log, stderr=subprocess.STDOUT, env=env)
                if done.returncode != 0:
                    tail = "".join(log_path.read_text().splitlines(keepends=True)[-30:])
                    raise BuildError(
                        f"{package.name}: '{' '.join(step[:2])}' failed "
                        f"(rc {done.returncode}); log {log_path}:\n{tail}"
                    )
        shutil.copyfile(
            Path(build_dir, "install_manifest.txt"), state / f"{package.name}.manifest"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("venv", nargs="?", type=Path, default=Path(sys.prefix))
    args = parser.parse_args(argv)
    venv = args.venv.resolve()
    state = venv / ".interfaces"
    state.mkdir(exist_ok=True)

    todo = []
    for package in packages():
        stamp = state / f"{package.name}.stamp"
        installed = site_packages(venv) / package.name / "__init__.py"
        if installed.is_file() and stamp.is_file() and stamp.read_text() == source_hash(package):
            continue
        prefix = provided_elsewhere(package.name, venv)
        if prefix is not None:
            print(f"interfaces: {package.name} is provided by {prefix}; not building it")
            continue
        todo.append(package)
    if not todo:
        return 0

    missing = missing_tools()
    if missing:
        print(
            f"interfaces: WARNING: cannot build {', '.join(p.name for p in todo)}: missing "
            f"{', '.join(missing)} (Debian/Ubuntu: apt-get install cmake g++ python3-dev). "
            "Without them /tf, /tf_static and nav2's speed_limit are unavailable.",
            file=sys.stderr,
        )
        return 0

    changed = rewrite_build_host_paths(venv)
    if changed:
        print(f"interfaces: pointed {changed} cmake export file(s) at this venv's Python")
    for package in todo:
        started = time.monotonic()
        stamp = state / f"{package.name}.stamp"
        stamp.unlink(missing_ok=True)
        uninstall(state / f"{package.name}.manifest")
        try:
            build(package, venv, state)
        except BuildError as err:
            print(f"interfaces: {err}", file=sys.stderr)
            return 1
        stamp.write_text(source_hash(package))
        print(f"interfaces: built {package.name} into {venv} ({time.monotonic() - started:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
