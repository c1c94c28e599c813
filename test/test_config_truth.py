"""One source of truth for configuration.

- Input profiles: ``proxmap_ros/inputs.py`` is the only module whose code names a model file of
  an input or gives a laser field of view a value; every other module reads it from there
  (the simulator's own laser hardware excepted, listed below with its reasons).
- Parameters: every node declares exactly its table's rows (``PARAMETERS`` of its module), with
  the table's defaults, ranges, choices and read-only flags, plus rclpy's and the lifecycle
  base's own (``use_sim_time``, ``autostart``).

The source checks read code only: docstrings and comments may name a file or an angle to explain
it.
"""

from __future__ import annotations

import ast
import math
import re
from pathlib import Path

import pytest

from proxmap_ros.core.params import DURABILITIES, RELIABILITIES, Param
from proxmap_ros.inputs import INPUTS, PROFILES, profile

PACKAGE = Path(__file__).resolve().parent.parent / "proxmap_ros"
TRUTH = PACKAGE / "inputs.py"
MODEL_FILES = sorted({p.model_file for p in PROFILES.values()})

#: Fields of view that are not the chain's (inputs.LASER_FOV_DEG): the simulator's laser hardware.
HARDWARE: dict[tuple[str, str], str] = {
    ("sim/render.py", "fov_deg ="): "LaserSpec's default: a simulated laser's own field of view",
    ("sim/collect.py", "laser_fov_deg ="): "the simulated Hokuyo of the Table III laser robots",
    ("sim/simbags.py", "laser_fov_deg ="): "the sim bags' 270 degree laser",
    ("cli/dataset.py", "--laser-fov default"): "the dataset generator's simulated laser",
}
#: Code of other branches that still names a model file or the chain's field of view, to be read
#: from inputs.py there. The test fails for anything listed nowhere, and for an entry that has
#: gone (shrink the list).
NOT_YET: dict[tuple[str, str], str] = {}
KNOWN = {**HARDWARE, **NOT_YET}


def _docstrings(tree: ast.AST) -> set[int]:
    """ids of the docstring constants of a module, its classes and functions."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                if isinstance(body[0].value.value, str):
                    found.add(id(body[0].value))
    return found


_MATH = {"pi", "tau", "radians", "degrees"}


def _angle(node: ast.AST | None) -> bool:
    """True for a non-zero number written in code: 90.0, math.pi / 2, math.radians(90.0)."""
    if node is None:
        return False

    def constant(n: ast.AST) -> bool:
        if isinstance(n, ast.Constant):
            return isinstance(n.value, (int, float)) and not isinstance(n.value, bool)
        if isinstance(n, ast.BinOp):
            return constant(n.left) and constant(n.right)
        if isinstance(n, ast.UnaryOp):
            return constant(n.operand)
        if isinstance(n, ast.Attribute):
            return n.attr in _MATH
        if isinstance(n, ast.Name):
            return n.id in _MATH
        if isinstance(n, ast.Call):
            name = getattr(n.func, "attr", getattr(n.func, "id", ""))
            return name in _MATH and all(constant(a) for a in n.args)
        return False

    if not constant(node):
        return False
    try:
        value = eval(compile(ast.Expression(node), "<fov>", "eval"), {"math": math, **vars(math)})
    except Exception:  # noqa: BLE001 - not a plain number after all
        return False
    return value != 0


def _fov(name: str) -> bool:
    """A laser's field of view by its name (a camera's, ``hfov``, is no input's setting)."""
    name = name.lower()
    return "fov" in name and "hfov" not in name


def offenders(path: Path) -> list[tuple[str, str]]:
    """(what, where) for each model file name and field of view value in ``path``'s code."""
    tree = ast.parse(path.read_text())
    docstrings = _docstrings(tree)
    out = []
    for node in ast.walk(tree):
        line = f"line {getattr(node, 'lineno', '?')}"
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            if id(node) in docstrings:
                continue
            for name in MODEL_FILES:
                if re.search(rf"(?<![\w.]){re.escape(name)}\b", node.value):
                    out.append((f"model file {name}", line))
        elif isinstance(node, ast.Dict):
            for key in node.keys:
                if isinstance(key, ast.Constant) and key.value == "laser.fov":
                    out.append(("laser.fov value", line))
        elif isinstance(node, ast.keyword) and node.arg and _fov(node.arg) and _angle(node.value):
            out.append((f"{node.arg}=", line))
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                name = getattr(t, "id", getattr(t, "attr", ""))
                if _fov(name) and _angle(node.value):
                    out.append((f"{name} =", line))
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "add_argument":
            options = [a.value for a in node.args if isinstance(a, ast.Constant)]
            if any(isinstance(o, str) and _fov(o) for o in options):
                for kw in node.keywords:
                    if kw.arg == "default" and _angle(kw.value):
                        out.append((f"{options[0]} default", line))
    return out


def _found() -> dict[tuple[str, str], list[str]]:
    found: dict[tuple[str, str], list[str]] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        if path == TRUTH:
            continue
        for what, where in offenders(path):
            found.setdefault((str(path.relative_to(PACKAGE)), what), []).append(where)
    return found


def test_only_inputs_py_names_model_files_and_fields_of_view():
    found = _found()
    new = {k: v for k, v in found.items() if k not in KNOWN}
    assert not new, "read these from proxmap_ros/inputs.py:\n" + "\n".join(
        f"{path}: {what} ({', '.join(lines)})" for (path, what), lines in sorted(new.items())
    )
    gone = sorted(set(KNOWN) - set(found))
    assert not gone, f"fixed, remove from KNOWN: {gone}"


def test_the_source_check_sees_what_it_should(tmp_path):
    code = tmp_path / "sample.py"
    code.write_text(
        '"""A docstring may say models/proxmap.pt and pi / 2."""\n'
        "import math\n"
        "# so may a comment: proxmap_laser.pt\n"
        'MODEL = "models/proxmap.pt"\n'
        "DEFAULT_FOV = math.pi / 2\n"
        "NO_FOV = 0.0\n"
        'chain = {"laser.fov": DEFAULT_FOV}\n'
        "model = make(fov=math.radians(90.0), yaw=math.pi / 2)\n"
        'parser.add_argument("--fov", type=float, default=math.degrees(math.pi / 2))\n'
        'help = f"default {x}: proxmap_laser.pt"\n'
    )
    found = [what for what, _ in offenders(code)]
    assert found.count("model file proxmap.pt") == 1
    assert found.count("model file proxmap_laser.pt") == 1
    assert {"DEFAULT_FOV =", "laser.fov value", "fov=", "--fov default"} <= set(found)
    assert len(found) == 6, found


def test_the_profiles_are_the_inputs_of_the_chain():
    assert set(INPUTS) == set(PROFILES) and all(profile(i).input == i for i in INPUTS)
    assert len(MODEL_FILES) == len(PROFILES)  # one model per input


# --- parameter tables against built nodes ------------------------------------------------------

#: parameters a node has that no table of this package declares: rclpy's and the lifecycle base's
RCLPY_OWN = {"use_sim_time", "start_type_description_service", "autostart"}


def _descriptor_matches(node, param: Param) -> None:
    d = node.describe_parameter(param.name)
    assert d.read_only == param.read_only, param.name
    assert param.description in d.description, param.name
    if param.min_value is not None or param.max_value is not None:
        r = (d.integer_range or d.floating_point_range)[0]
        low, high = param.min_value, param.max_value
        assert low is None or r.from_value == pytest.approx(low), param.name
        assert high is None or r.to_value == pytest.approx(high), param.name
    else:
        assert not d.integer_range and not d.floating_point_range, param.name
    if param.choices is not None:
        assert d.additional_constraints == "one of: " + ", ".join(param.choices), param.name


def _check(node, table, overridden=()) -> None:
    declared = set(node.list_parameters([], 0).names) - RCLPY_OWN
    assert declared == set(table.names), (
        f"declared, not in the table: {sorted(declared - set(table.names))}; "
        f"in the table, not declared: {sorted(set(table.names) - declared)}"
    )
    for param in table:
        value = node.get_parameter(param.name).value
        if param.name not in overridden:
            assert value == param.default and type(value) is type(param.default), param.name
        _descriptor_matches(node, param)


@pytest.mark.parametrize("sensor", INPUTS)
def test_the_mapper_declares_its_inputs_table(context, sensor):
    from proxmap_ros.nodes import occupancy_mapper as m

    node = m.OccupancyMapperNode(context=context, input=sensor)
    try:
        _check(node, m.parameters(sensor), overridden={"input"})
    finally:
        node.destroy_node()
    assert set(m.PARAMETERS.names) == set(m.parameters("depth").names) | set(
        m.parameters("scan").names
    )


def test_the_predictor_declares_its_table(context):
    from proxmap_ros.nodes import predictor as p

    model = str(profile("depth").model_path())
    node = p.PredictorNode(context=context, model=model, device="cpu")
    try:
        _check(node, p.PARAMETERS, overridden={"model", "device"})
        assert p.PARAMETERS["model"].default == str(p.default_model_path())
    finally:
        node.destroy_node()


def test_the_governor_declares_its_table(context):
    from proxmap_ros.nodes import speed_governor as s

    node = s.SpeedGovernor(context=context)
    try:
        _check(node, s.PARAMETERS)
        assert node.settings == s.PARAMETERS.settings(s.PARAMETERS.defaults())
    finally:
        node.destroy_node()


def test_qos_rows_speak_the_runtime_layers_policies():
    from proxmap_ros.ros import qos

    assert tuple(qos._RELIABILITY) == RELIABILITIES
    assert tuple(qos._DURABILITY) == DURABILITIES


def test_navigate_ros_forwards_every_navigation_setting_the_nodes_have():
    from proxmap_ros.core.completion import CONFIDENCE_PARAMETERS, ConfidenceMapping
    from proxmap_ros.core.governor import GOVERNOR_PARAMETERS
    from proxmap_ros.core.speed_law import RateLimits, SpeedLawParams
    from proxmap_ros.nav.episode import Episode, NavParams
    from proxmap_ros.nav.methods import method
    from proxmap_ros.nodes.ros_runner import node_parameters

    params = NavParams(
        law=SpeedLawParams(robot_width=0.5, min_scale=0.3, unknown_confidence=0.1, percentile=7.0),
        rates=RateLimits(0.7, 1.5),
        memory_time=4.0,
        mapping=ConfidenceMapping(95, 80, True),
    )
    ep = Episode(0, "custom", "living", 0, (0.0, 0.0), 0.0, (1.0, 0.0), 1, 1.0, 1.0)
    p = node_parameters(method("proxmap-laser"), ep, params)
    governor = GOVERNOR_PARAMETERS.settings(p["speed_governor"])
    assert governor.law == params.law and governor.rates == params.rates
    assert governor.memory_time == 4.0 and not governor.scale_angular
    assert CONFIDENCE_PARAMETERS.settings(p["predictor"]) == params.mapping
    scan = profile("scan")
    assert p["occupancy_mapper"] == scan.chain_defaults()["occupancy_mapper"]
    assert Path(p["predictor"]["model"]).name == scan.model_file
