"""The package's layers: imports only run downwards, and modules stay a readable size.

From the bottom: the pure core, then data and pictures, the rclpy runtime (``ros``), the bag
tools, the simulator and the learning side (side by side, neither importing the other), closed
loop navigation, the nodes, and the command line on top. A module may import its own layer's
package and any lower one, never a higher one or a sibling.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "proxmap_ros"
RANK = {
    "core": 0,
    "shutdown": 0,
    "resources": 0,
    "__init__": 0,
    "data": 1,
    "inputs": 1,
    "viz": 1,
    "ros": 2,
    "bag": 3,
    "sim": 4,
    "learning": 4,
    "nav": 5,
    "nodes": 6,
    "cli": 7,
    "launch_plan": 7,
}
#: the world generator is one long table of furniture rules, read top to bottom
LONG_MODULES_ALLOWED = {"sim/world.py"}
MAX_LINES = 500


def _imports(path: Path) -> set[str]:
    """Top-level packages of proxmap_ros that ``path`` imports (relative or absolute)."""
    rel = path.relative_to(PACKAGE).parts
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.ImportFrom):
            continue
        if node.level == 0:
            if node.module and node.module.startswith("proxmap_ros."):
                found.add(node.module.split(".")[1])
            continue
        base = list(rel[:-1])[: len(rel) - node.level] if node.level > 1 else list(rel[:-1])
        parts = base + [p for p in (node.module or "").split(".") if p]
        if parts:
            found.add(parts[0])
        else:  # from .. import x (x a module of the package root)
            found.update(alias.name for alias in node.names)
    return {p[:-3] if p.endswith(".py") else p for p in found}


def _layer(path: Path) -> str:
    rel = path.relative_to(PACKAGE).parts
    return rel[0] if len(rel) > 1 else rel[0][:-3]


def test_no_import_runs_up_or_sideways():
    wrong = []
    for path in sorted(PACKAGE.rglob("*.py")):
        layer = _layer(path)
        for target in _imports(path):
            if target == layer or target not in RANK:
                continue
            if RANK[target] >= RANK[layer]:
                wrong.append(f"{path.relative_to(PACKAGE)} imports {target}")
    assert not wrong, "\n".join(wrong)


def test_every_package_has_a_layer():
    tops = {_layer(p) for p in PACKAGE.rglob("*.py")}
    assert tops <= set(RANK), tops - set(RANK)


def test_modules_stay_under_500_lines():
    long = [
        f"{p.relative_to(PACKAGE)}: {len(p.read_text().splitlines())}"
        for p in sorted(PACKAGE.rglob("*.py"))
        if len(p.read_text().splitlines()) > MAX_LINES
        and str(p.relative_to(PACKAGE)) not in LONG_MODULES_ALLOWED
    ]
    assert not long, "\n".join(long)
