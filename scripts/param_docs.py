"""Rewrite the parameter blocks of docs/nodes/<node>.md from the nodes' parameter tables.

    python scripts/param_docs.py          # rewrite the blocks
    python scripts/param_docs.py --check  # exit 1 (and name the files) if a block is stale

Each node module's ``PARAMETERS`` (``core.params.ParamTable``) is the one source of a
parameter's name, type, default, range and meaning; the block between ``<!-- BEGIN parameters
-->`` and ``<!-- END parameters -->`` is generated from it (``core.params.markdown_rows``), under a
line naming the modules whose tables the rows come from, so the way from the docs to the source
is one step. QoS rows (``qos.<endpoint>.*``) are left to docs/interfaces.md, which lists every
endpoint's QoS in one table. ``test/test_param_docs.py`` fails while a block is stale.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import pkgutil
import sys
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parent.parent
BEGIN = "<!-- BEGIN parameters -->"
END = "<!-- END parameters -->"
#: node -> the module whose PARAMETERS it declares
NODES = {
    "occupancy_mapper": "proxmap_ros.nodes.occupancy_mapper",
    "predictor": "proxmap_ros.nodes.predictor",
    "speed_governor": "proxmap_ros.nodes.speed_governor",
}


def _documented(param) -> bool:
    return not param.name.startswith("qos.")


def _assigned(module: ModuleType) -> set[str]:
    """Names a module assigns at its top level (not the ones it imports)."""
    tree = ast.parse(Path(module.__file__ or "").read_text())
    names = set()
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else []
        if isinstance(node, ast.AnnAssign):
            targets = [node.target]
        names.update(t.id for t in targets if isinstance(t, ast.Name))
    return names


def _sources(module: ModuleType, params) -> list[str]:
    """The modules whose tables define the rows: a core module's first, else the node's own."""
    import proxmap_ros.core as core
    from proxmap_ros.core.params import ParamTable

    owner: dict[int, str] = {}
    candidates = [
        importlib.import_module(f"proxmap_ros.core.{m.name}")
        for m in pkgutil.iter_modules(core.__path__)
    ] + [module]
    for mod in candidates:
        for name in sorted(_assigned(mod)):
            value = getattr(mod, name)
            if isinstance(value, ParamTable):
                for p in value:
                    owner.setdefault(id(p), mod.__name__)
    names = []
    for p in params:
        name = owner[id(p)]
        if name not in names:
            names.append(name)
    return [f"`{n.replace('.', '/')}.py`" for n in names]


def block(node: str) -> list[str]:
    """The generated lines between the markers of docs/nodes/<node>.md."""
    from proxmap_ros.core.params import markdown_rows

    module = importlib.import_module(NODES[node])
    params = [p for p in module.PARAMETERS if _documented(p)]
    sources = _sources(module, params)
    where = ", ".join(sources[:-1]) + " and " + sources[-1] if len(sources) > 1 else sources[0]
    return [
        f"_Written by `scripts/param_docs.py` from the parameter tables in {where}: change "
        "a parameter there, then run the script._",
        "",
        *markdown_rows(params),
    ]


def rewrite(text: str, lines: list[str]) -> str:
    """``text`` with its parameter block replaced by ``lines``."""
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise ValueError(f"expected one {BEGIN} ... {END} block")
    head, rest = text.split(BEGIN)
    _, tail = rest.split(END)
    return head + BEGIN + "\n" + "\n".join(lines) + "\n" + END + tail


def doc_path(node: str) -> Path:
    return REPO / "docs" / "nodes" / f"{node}.md"


def stale() -> list[Path]:
    """The docs whose block differs from what the tables say."""
    out = []
    for node in NODES:
        path = doc_path(node)
        text = path.read_text()
        if rewrite(text, block(node)) != text:
            out.append(path)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only report stale blocks")
    args = parser.parse_args(argv)
    if args.check:
        paths = stale()
        for path in paths:
            print(f"{path.relative_to(REPO)}: stale; run python scripts/param_docs.py")
        return 1 if paths else 0
    for node in NODES:
        path = doc_path(node)
        text = path.read_text()
        new = rewrite(text, block(node))
        if new != text:
            path.write_text(new)
            print(f"rewrote {path.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
