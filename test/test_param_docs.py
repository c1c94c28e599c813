"""The parameter blocks of docs/nodes/<node>.md are what the nodes' tables say.

``scripts/param_docs.py`` writes them; this fails while one is stale, naming the fix.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def param_docs():
    spec = importlib.util.spec_from_file_location("param_docs", REPO / "scripts" / "param_docs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_node_docs_show_the_tables(param_docs):
    stale = param_docs.stale()
    assert not stale, f"stale: {[str(p.relative_to(REPO)) for p in stale]}; run " + (
        "python scripts/param_docs.py"
    )


def test_every_documented_row_is_a_table_row_and_qos_is_left_to_interfaces(param_docs):
    from proxmap_ros.nodes import speed_governor

    lines = param_docs.block("speed_governor")
    rows = [line for line in lines if line.startswith("| `")]
    names = [line.split("`")[1] for line in rows]
    assert names == [p.name for p in speed_governor.PARAMETERS if not p.name.startswith("qos.")]
    assert "proxmap_ros/core/governor_settings.py" in lines[0]


def test_rewrite_replaces_only_the_block(param_docs):
    text = "# Node\n\nbefore\n<!-- BEGIN parameters -->\nold\n<!-- END parameters -->\nafter\n"
    new = param_docs.rewrite(text, ["a", "b"])
    assert (
        new
        == "# Node\n\nbefore\n<!-- BEGIN parameters -->\na\nb\n<!-- END parameters -->\nafter\n"
    )
    assert param_docs.rewrite(new, ["a", "b"]) == new
    with pytest.raises(ValueError, match="one"):
        param_docs.rewrite("no markers", ["a"])
