"""docs/interfaces.md and the node reference, read as data and checked against the code.

The interface document is a contract only while it says what runs. This test parses its tables
(and the parameter blocks of docs/nodes/*.md) and compares every cell with the code: the grid
constants and geometry of ``core.grid``, the free-confidence mapping of ``core.completion``, and
the endpoints, QoS, parameters and lifecycle services of real nodes built in a private rclpy
context (no executor is spun, nothing is published). It also keeps README.md short and every
relative link in README.md and docs/ pointing at a file that exists.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from proxmap_ros.core import completion as comp
from proxmap_ros.core import grid as g

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
INTERFACES = DOCS / "interfaces.md"
NODE_DOCS = {
    name: DOCS / "nodes" / f"{name}.md"
    for name in ("occupancy_mapper", "predictor", "speed_governor", "sim_robot")
}
README_MAX_LINES = 250

# rclpy's own endpoints and services, which every node has and the contract does not list
RCLPY_TOPICS = {"/parameter_events", "/rosout"}
RCLPY_SERVICES = {
    "describe_parameters",
    "get_parameters",
    "get_parameter_types",
    "list_parameters",
    "set_parameters",
    "set_parameters_atomically",
    "get_type_description",
}
RCLPY_PARAMETERS = {"use_sim_time", "start_type_description_service"}
# sim_robot needs a start on free floor: the bundled drive's world and first pose
SIM_WORLD = {
    "world_file": str(REPO / "bags" / "sim_living_world.json"),
    "start_x": 0.956,
    "start_y": 4.275,
    "goal_x": 3.0,
    "goal_y": 4.275,
}


# --- reading markdown --------------------------------------------------------------------------


def _cells(line: str) -> list[str]:
    """The cells of one table row; ``\\|`` is a literal bar inside a cell."""
    parts = re.split(r"(?<!\\)\|", line.strip().strip("|"))
    return [p.strip().replace("\\|", "|") for p in parts]


def tables(text: str) -> list[list[dict[str, str]]]:
    """Every markdown table of ``text`` as a list of {header: cell} rows."""
    lines = text.splitlines()
    out = []
    i = 0
    while i < len(lines) - 1:
        if lines[i].lstrip().startswith("|") and re.match(r"^\s*\|[\s:|-]+\|\s*$", lines[i + 1]):
            header = [h.strip("`") for h in _cells(lines[i])]
            rows = []
            i += 2
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                rows.append(dict(zip(header, _cells(lines[i]))))
                i += 1
            out.append(rows)
        else:
            i += 1
    return out


def table(text: str, *columns: str) -> list[dict[str, str]]:
    """The one table whose header starts with ``columns``."""
    found = [t for t in tables(text) if t and list(t[0])[: len(columns)] == list(columns)]
    assert len(found) == 1, f"expected one table with columns {columns}, found {len(found)}"
    return found[0]


def code(cell: str) -> str:
    """A cell's value without its backticks."""
    return cell.strip().strip("`")


def number(cell: str) -> float:
    return float(code(cell))


def literal(cell: str) -> tuple[bool, Any]:
    """(True, value) for a plain cell: a number, true/false, `""` or one `backticked` word."""
    text = cell.strip()
    if text in ("true", "false"):
        return True, text == "true"
    if re.fullmatch(r"-?\d+", text):
        return True, int(text)
    if re.fullmatch(r"-?\d+\.\d*(e-?\d+)?", text):
        return True, float(text)
    if text in ('`""`', '""'):
        return True, ""
    if re.fullmatch(r"`[^`\s]+`", text):
        return True, text.strip("`")
    return False, None


@pytest.fixture(scope="module")
def doc() -> str:
    return INTERFACES.read_text()


# --- the grid ----------------------------------------------------------------------------------


def test_grid_constants_are_core_grids(doc):
    rows = table(doc, "constant", "value")
    assert {code(r["constant"]) for r in rows} >= {"COUNT_MIN", "COUNT_MAX", "WIRE_UNKNOWN"}
    for row in rows:
        name = code(row["constant"])
        assert hasattr(g, name), f"docs/interfaces.md names {name}, which core/grid.py lacks"
        assert getattr(g, name) == pytest.approx(number(row["value"])), name


def test_geometry_is_the_proximal_grid(doc):
    rows = {code(r["quantity"]): number(r["value"]) for r in table(doc, "quantity", "value")}
    grid = g.PROXIMAL_GRID
    assert rows == pytest.approx(
        {
            "size": grid.size,
            "resolution": grid.resolution,
            "extent": grid.extent,
            "origin_x": grid.origin_x,
            "origin_y": grid.origin_y,
        }
    )


def test_every_count_its_wire_value_class_and_sensed_confidence(doc):
    rows = table(doc, "count", "P(occupied)", "wire", "class")
    counts = np.array([int(r["count"]) for r in rows])
    assert counts.tolist() == list(range(g.COUNT_MIN, g.COUNT_MAX + 1))
    wire = g.encode_counts(counts)
    assert wire.tolist() == [int(r["wire"]) for r in rows]
    prob = g.counts_to_prob(counts)
    assert prob == pytest.approx([float(r["P(occupied)"]) for r in rows], abs=5e-5)
    classes = g.counts_to_class(counts.astype(g.COUNT_DTYPE))
    assert [g.CLASS_NAMES[c] for c in classes] == [r["class"] for r in rows]
    sensed = comp.ConfidenceMapping().sensed(wire)
    assert sensed.tolist() == [int(r["sensed free confidence"]) for r in rows]
    assert g.decode_counts(wire).tolist() == counts.tolist()  # lossless, as the page says


# --- free confidence ---------------------------------------------------------------------------


def test_confidence_mapping_defaults(doc):
    rows = table(doc, "field", "parameter", "default")
    mapping = comp.ConfidenceMapping()
    assert {code(r["field"]) for r in rows} == set(mapping.__dataclass_fields__)
    for row in rows:
        ok, value = literal(row["default"])
        assert ok and getattr(mapping, code(row["field"])) == value, row


def test_worked_cells_are_what_the_predictor_publishes(doc):
    rows = table(doc, "observed", "model class", "P(free)", "P(occupied)", "stop")
    assert len(rows) >= 8
    for row in rows:
        mapping = comp.ConfidenceMapping(predicted_obstacles_stop=literal(row["stop"])[1])
        observed = np.array([[int(row["observed"])]], dtype=g.COUNT_DTYPE)
        classes = np.array([[g.CLASS_NAMES.index(row["model class"])]])
        predicted, confidence = comp.complete_counts(
            observed,
            classes,
            np.array([[float(row["P(free)"])]]),
            np.array([[float(row["P(occupied)"])]]),
            mapping,
        )
        got = (int(predicted[0, 0]), int(confidence[0, 0]))
        assert got == (int(row["predicted wire"]), int(row["free confidence"])), row


# --- nodes: endpoints, QoS, parameters, services -----------------------------------------------


def _type_name(cls) -> str:
    """``sensor_msgs/msg/LaserScan`` for a generated rclpy message or service class."""
    package, kind = cls.__module__.split(".")[:2]
    return f"{package}/{kind}/{cls.__name__}"


def _policy(value) -> str:
    return value.name.lower()


def _snapshot(node) -> dict[str, Any]:
    """What the contract speaks of, read from a built node."""
    names = node.list_parameters([], 0).names
    params = {n: node.get_parameter(n) for n in names}
    endpoints = set()
    for direction, entities in (("pub", node.publishers), ("sub", node.subscriptions)):
        for e in entities:
            if e.topic_name in RCLPY_TOPICS:
                continue
            qos = e.qos_profile
            endpoints.add(
                (
                    direction,
                    e.topic_name,
                    _type_name(e.msg_type),
                    _policy(qos.reliability),
                    qos.depth,
                    _policy(qos.durability),
                )
            )
    return {
        "name": node.get_name(),
        "values": {n: p.value for n, p in params.items()},
        "types": {n: p.type_.name.lower() for n, p in params.items()},
        "descriptors": {n: node.describe_parameter(n) for n in names},
        "endpoints": endpoints,
        "services": {(s.srv_name, _type_name(s.srv_type)) for s in node.services},
    }


# Two graphs cover every `when` of the topic table: depth + Twist (commands out), and scan +
# TwistStamped with both outputs (without the predictor, whose model load is the slow step).
CONFIGS: tuple[dict[str, Any], ...] = (
    {"input": "depth", "cmd_vel_type": "twist", "predictor": True},
    {"input": "scan", "cmd_vel_type": "twist_stamped", "predictor": False, "output": "both"},
)


@pytest.fixture(scope="module")
def graphs() -> list[dict[str, dict[str, Any]]]:
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context

    from proxmap_ros.inputs import profile
    from proxmap_ros.nodes import composition
    from proxmap_ros.nodes.sim_robot import SimRobotNode

    out = []
    for config in CONFIGS:
        context = Context()
        rclpy.init(context=context)
        nodes = []
        # the chain's model for the predictor; without it the nodes' own defaults
        defaults = profile(config["input"]).chain_defaults() if config["predictor"] else None
        try:
            stages = [s for s in composition.CHAIN if config["predictor"] or s.name != "predictor"]
            built, skipped = composition.build_chain(
                stages,
                context=context,
                required=[s.name for s in stages],
                parameters={
                    "occupancy_mapper": {"input": config["input"]},
                    "speed_governor": {
                        "cmd_vel_type": config["cmd_vel_type"],
                        "output": config.get("output", "cmd_vel"),
                    },
                },
                defaults=defaults,
            )
            nodes = [node for _, node in built]
            nodes.append(
                SimRobotNode(
                    context=context,
                    parameter_overrides={
                        **SIM_WORLD,
                        "input": config["input"],
                        "cmd_vel_type": config["cmd_vel_type"],
                    },
                )
            )
            out.append({node.get_name(): _snapshot(node) for node in nodes})
        finally:
            for node in nodes:
                node.destroy_node()
            rclpy.shutdown(context=context)
    return out


def _applies(when: str, node: dict[str, Any]) -> bool:
    when = code(when)
    if when == "-":
        return True
    if when.startswith("import:"):
        return importlib.util.find_spec(when[len("import:") :]) is not None
    if " & " in when:
        return all(_applies(part, node) for part in when.split(" & "))
    if "!=" in when:
        name, _, value = when.partition("!=")
        return str(node["values"][name]).lower() != value
    name, _, value = when.partition("=")
    return str(node["values"][name]).lower() == value


def _topic_rows(doc: str) -> list[dict[str, str]]:
    return table(doc, "node", "dir", "topic", "type", "qos parameter")


def test_topic_table_is_every_endpoint_of_every_node(doc, graphs):
    rows = _topic_rows(doc)
    for graph in graphs:
        for name, node in graph.items():
            expected = {
                (
                    r["dir"],
                    "/" + code(r["topic"]).lstrip("/"),
                    code(r["type"]),
                    r["reliability"],
                    int(r["depth"]),
                    r["durability"],
                )
                for r in rows
                if r["node"] == name and _applies(r["when"], node)
            }
            got = node["endpoints"]
            assert got == expected, (
                f"{name}: endpoints the doc lacks: {sorted(got - expected)}; "
                f"doc rows the node lacks: {sorted(expected - got)}"
            )


def test_qos_parameters_are_the_documented_defaults(doc, graphs):
    rows = _topic_rows(doc)
    for graph in graphs:
        for name, node in graph.items():
            documented = {code(r["qos parameter"]) for r in rows if r["node"] == name}
            declared = {n.rsplit(".", 1)[0] for n in node["values"] if n.startswith("qos.")}
            assert declared <= documented, f"{name}: undocumented QoS {declared - documented}"
            for r in rows:
                qos = code(r["qos parameter"])
                if r["node"] != name or qos == "-" or not _applies(r["when"], node):
                    continue
                values = node["values"]
                assert (
                    values[f"{qos}.reliability"],
                    values[f"{qos}.depth"],
                    values[f"{qos}.durability"],
                ) == (r["reliability"], int(r["depth"]), r["durability"]), (name, qos)
                assert node["descriptors"][f"{qos}.depth"].read_only, (name, qos)


def test_frames_are_the_nodes_frame_parameters(doc, graphs):
    rows = table(doc, "frame", "convention", "set by (node.parameter)")
    nodes = graphs[0]
    checked = 0
    for row in rows:
        for ref in re.findall(r"`([a-z_]+)\.([a-z_]+)`", row["set by (node.parameter)"]):
            assert nodes[ref[0]]["values"][ref[1]] == code(row["frame"]), (row["frame"], ref)
            checked += 1
    assert checked >= 3


def test_lifecycle_services_and_autostart(doc, graphs):
    services = {code(r["service"]): code(r["type"]) for r in table(doc, "service", "type")}
    nodes = {code(r["node"]): r for r in table(doc, "node", "executable", "lifecycle")}
    for graph in graphs:
        assert set(graph) <= set(nodes)
        for name, node in graph.items():
            own = {
                (srv, kind)
                for srv, kind in node["services"]
                if srv.rsplit("/", 1)[-1] not in RCLPY_SERVICES
            }
            if nodes[name]["lifecycle"] == "yes":
                assert own == {(f"/{name}/{srv}", kind) for srv, kind in services.items()}
                ok, autostart = literal(nodes[name]["autostart"])
                assert ok and node["values"]["autostart"] is autostart
                assert node["descriptors"]["autostart"].read_only
            else:
                assert own == set(), f"{name} is documented as a plain node"
                assert "autostart" not in node["values"]


# --- the node reference: parameter blocks ------------------------------------------------------


def _parameter_block(path: Path) -> list[dict[str, str]]:
    text = path.read_text()
    assert text.count("<!-- BEGIN parameters -->") == 1, path
    assert text.count("<!-- END parameters -->") == 1, path
    block = text.split("<!-- BEGIN parameters -->")[1].split("<!-- END parameters -->")[0]
    return table(block, "parameter", "type", "default", "range/choices", "meaning")


def _range(descriptor) -> tuple[str, Any]:
    if descriptor.integer_range:
        r = descriptor.integer_range[0]
        return "range", (r.from_value, r.to_value)
    if descriptor.floating_point_range:
        r = descriptor.floating_point_range[0]
        return "range", (r.from_value, r.to_value)
    if descriptor.additional_constraints.startswith("one of: "):
        return "choices", set(descriptor.additional_constraints[len("one of: ") :].split(", "))
    return "none", None


# parameters a node doc does not list in its block: QoS (docs/interfaces.md), autostart
# (docs/nodes/lifecycle.md) and rclpy's own
def _listed(name: str) -> bool:
    return not (name.startswith("qos.") or name == "autostart" or name in RCLPY_PARAMETERS)


@pytest.mark.parametrize("node_name", sorted(NODE_DOCS))
def test_node_parameter_tables_match_the_node(node_name, graphs):
    rows = _parameter_block(NODE_DOCS[node_name])
    documented = {code(r["parameter"]): r for r in rows}
    assert len(documented) == len(rows), f"{node_name}: a parameter is listed twice"
    # the mapper declares only its input's parameters: the two graphs hold both inputs
    declared: dict[str, Any] = {}
    for node in (graph[node_name] for graph in graphs if node_name in graph):
        for name in node["values"]:
            if _listed(name):
                declared[name] = (
                    node["types"][name],
                    node["values"][name],
                    node["descriptors"][name],
                )
    assert set(documented) == set(declared), (
        f"{node_name}: undocumented {sorted(set(declared) - set(documented))}, "
        f"not declared {sorted(set(documented) - set(declared))}"
    )
    overridden = set(SIM_WORLD) if node_name == "sim_robot" else set()
    overridden |= {"input", "cmd_vel_type", "model", "output"}  # set by the test graphs
    for name, row in documented.items():
        kind, value, descriptor = declared[name]
        assert row["type"] == kind, (node_name, name)
        ok, default = literal(row["default"])
        if ok and name not in overridden:
            if isinstance(default, float) or isinstance(value, float):
                assert value == pytest.approx(default), (node_name, name)
            else:
                assert value == default, (node_name, name)
        what, expected = _range(descriptor)
        cell = row["range/choices"].strip()
        if what == "range":
            low, high = (float(x) for x in cell.strip("[]").split(","))
            assert (low, high) == pytest.approx(expected, rel=1e-5), (node_name, name)
        elif what == "choices":
            assert set(re.findall(r"`([^`]+)`", cell)) == expected, (node_name, name)
        else:
            assert cell == "-", (node_name, name, cell)


# --- README and links --------------------------------------------------------------------------


def test_readme_is_short_and_keeps_the_two_commands():
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) <= README_MAX_LINES
    assert "bash scripts/demo.sh" in text and "bash scripts/test.sh" in text
    assert "shared/INTERFACES.md" not in text


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    in_code = False
    for line in path.read_text().splitlines():
        if line.startswith("```"):
            in_code = not in_code
        if in_code or not re.match(r"#{1,6} ", line):
            continue
        slug = _slug(line.lstrip("#"))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


MARKDOWN = [REPO / "README.md"] + sorted(DOCS.rglob("*.md"))


@pytest.mark.parametrize("path", MARKDOWN, ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_point_at_files(path):
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
    text = re.sub(r"`[^`\n]*`", "", text)
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+:", target):
            continue  # http:, https:, mailto:
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path
        if not dest.exists():
            broken.append(target)
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            broken.append(target)
    assert not broken, f"{path.relative_to(REPO)}: broken links {broken}"


def test_slugs_follow_github():
    assert _slug(" Topics and QoS") == "topics-and-qos"
    assert _slug(" ProxMaP on a real robot's bag: the Intel Research Lab drive") == (
        "proxmap-on-a-real-robots-bag-the-intel-research-lab-drive"
    )
