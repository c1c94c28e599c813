"""Put the package's console scripts where `ros2 run` looks: <prefix>/lib/proxmap_ros/.

colcon installs them there (setup.cfg's script_dir), but the editable pip install ignores
setup.cfg and writes them to <prefix>/bin only, so `ros2 run proxmap_ros <node>` (which lists the
executables in <prefix>/lib/<package>/) found none. This links every console_scripts entry point
of the installed distribution into that folder, so the list is the one in setup.py, nowhere else.

    python scripts/link_executables.py PREFIX [--bin DIR]

PREFIX is the venv (.venv); the scripts are taken from DIR (default PREFIX/bin). Links are
relative and the folder is rebuilt on each run, so a removed entry point leaves no stale link.
"""

from __future__ import annotations

import argparse
import os
import sys
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

PACKAGE = "proxmap_ros"


def console_scripts() -> list[str]:
    return sorted(
        e.name for e in distribution(PACKAGE).entry_points if e.group == "console_scripts"
    )


def link(prefix: Path, bin_dir: Path) -> list[Path]:
    target_dir = prefix / "lib" / PACKAGE
    if target_dir.is_dir():
        for old in target_dir.iterdir():
            if old.is_symlink():
                old.unlink()
    target_dir.mkdir(parents=True, exist_ok=True)
    made = []
    for name in console_scripts():
        script = bin_dir / name
        if not script.is_file():
            raise FileNotFoundError(
                f"console script '{script}' is missing (pip install -e . first)"
            )
        path = target_dir / name
        if path.exists() and not path.is_symlink():
            raise FileExistsError(f"'{path}' exists and is not a link this script made")
        path.symlink_to(os.path.relpath(script, target_dir))
        made.append(path)
    return made


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("prefix", type=Path)
    parser.add_argument(
        "--bin", type=Path, help="where the console scripts are (default PREFIX/bin)"
    )
    args = parser.parse_args(argv)
    try:
        link(args.prefix, args.bin or args.prefix / "bin")
    except (PackageNotFoundError, FileNotFoundError, FileExistsError) as err:
        print(f"link_executables: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
