"""Where the package's installed files (models/, bags/, config/, launch/) are.

Three installs must all work: a colcon install (ament index under the install prefix), a pip
install into a venv (data_files under ``sys.prefix/share/proxmap_ros``) and an editable source
checkout (the files are in the repository itself). The first that has ``package.xml`` wins.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE = "proxmap_ros"
_SOURCE_ROOT = Path(__file__).resolve().parent.parent


def share_dir() -> Path:
    candidates = []
    if os.environ.get("AMENT_PREFIX_PATH"):
        try:
            from ament_index_python.packages import (
                PackageNotFoundError,
                get_package_share_directory,
            )

            try:
                candidates.append(Path(get_package_share_directory(PACKAGE)))
            except PackageNotFoundError:
                pass
        except ImportError:
            pass
    candidates += [Path(sys.prefix) / "share" / PACKAGE, _SOURCE_ROOT]
    for c in candidates:
        if (c / "package.xml").is_file():
            return c
    return _SOURCE_ROOT


def model_path(name: str) -> Path:
    return share_dir() / "models" / name


def bag_path(name: str) -> Path:
    return share_dir() / "bags" / name


def source_commit() -> str:
    """The git commit the package runs from ('+ local changes' when tracked files differ), or
    'not a git checkout' for an install: tables name what made them."""
    import subprocess

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(_SOURCE_ROOT), *args],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()

    try:
        commit = git("rev-parse", "--short=12", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return "not a git checkout"
    return commit + (" + local changes" if dirty else "")


def file_sha256(path: Path) -> str:
    """The sha256 of a file's bytes (model files are named by content in every table)."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
