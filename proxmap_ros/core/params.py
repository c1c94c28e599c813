"""Parameter tables: each node parameter's name, type, default, range and meaning, declared once.

A table lives next to the settings dataclass it fills (``core.governor_settings``'s
``GOVERNOR_PARAMETERS`` beside ``GovernorSettings``, for example); a node's rows that fill no
dataclass sit at the top of the node module, whose ``PARAMETERS`` is the node's whole table. A
row that fills a dataclass field takes its default from that field, so a default is written in
one place only. The node declares the table (``ros.parameters.declare_table``) and builds its
settings from the values (``ParamTable.settings``); the docs (``docs/nodes/<node>.md``, written by
``scripts/param_docs.py``) and the real-node runner (``ParamTable.values_of``) read the same
rows. Pure Python: no rclpy.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from typing import Any, Iterable, Iterator, Mapping

#: The types a ROS parameter of this package may have (the type is the default's)
ParamValue = bool | int | float | str


@dataclass(frozen=True)
class Param:
    """One ROS parameter. ``field``: dotted path into the table's settings dataclass, if any."""

    name: str
    default: ParamValue
    description: str
    min_value: float | None = None
    max_value: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False
    field: str | None = None
    #: the value that stands for the field's None (a ROS parameter cannot be None)
    none_value: ParamValue | None = None
    #: what the docs show as the default when the value depends on the installation
    doc_default: str | None = None

    def __post_init__(self) -> None:
        if self.choices is not None and self.default not in self.choices:
            raise ValueError(f"{self.name}: default {self.default!r} is not one of its choices")
        if isinstance(self.default, bool) and (self.min_value, self.max_value) != (None, None):
            raise ValueError(f"{self.name}: a boolean has no range")
        if isinstance(self.default, (int, float)) and not isinstance(self.default, bool):
            low = -float("inf") if self.min_value is None else self.min_value
            high = float("inf") if self.max_value is None else self.max_value
            if not low <= self.default <= high:
                raise ValueError(f"{self.name}: default {self.default} is outside its range")

    @property
    def type_name(self) -> str:
        """The ROS parameter type, as ``ros2 param describe`` names it."""
        return {bool: "bool", int: "integer", float: "double", str: "string"}[type(self.default)]

    def default_text(self) -> str:
        """The default as the docs show it: true, 2.0, `twist`, `""`."""
        if self.doc_default is not None:
            return self.doc_default
        if isinstance(self.default, bool):
            return "true" if self.default else "false"
        if isinstance(self.default, str):
            return f"`{self.default}`" if self.default else '`""`'
        return repr(self.default)

    def range_text(self) -> str:
        """The range or the choices, for docs ('-' when unbounded)."""
        if self.choices is not None:
            return " \\| ".join(f"`{c}`" for c in self.choices)
        if self.min_value is None and self.max_value is None:
            return "-"
        return f"[{_number(self.min_value)}, {_number(self.max_value)}]"


def _number(value: float | None) -> str:
    """A bound for the docs: integral values in full (2**40 stays exact), others to 6 digits."""
    if value is None:
        return ""
    if float(value).is_integer() and abs(value) < 1e16:
        return str(int(value))
    return f"{value:g}"


def field_default(settings_type: type, path: str) -> Any:
    """The default of the (possibly nested, dotted) field ``path`` of a dataclass type."""
    value: Any = settings_type()
    for part in path.split("."):
        value = getattr(value, part)
    return value


def from_field(settings_type: type, path: str, name: str, description: str, **kw: Any) -> Param:
    """A row whose default is the dataclass field's own (written there, nowhere else)."""
    default = field_default(settings_type, path)
    if default is None:
        default = kw.get("none_value")
    if isinstance(default, (int, float)) and not isinstance(default, bool):
        # an integer-valued float field stays a double parameter (ROS types are strict)
        default = type(default)(default)
    return Param(name, default, description, field=path, **kw)


def _replace_path(obj: Any, path: list[str], value: Any) -> Any:
    head = path[0]
    if len(path) == 1:
        old = getattr(obj, head)
        if isinstance(old, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        return dataclasses.replace(obj, **{head: value})
    return dataclasses.replace(obj, **{head: _replace_path(getattr(obj, head), path[1:], value)})


@dataclass(frozen=True)
class ParamTable:
    """The parameters of one node (or one part of it) and the settings dataclass they fill."""

    params: tuple[Param, ...]
    settings_type: type | None = None

    def __post_init__(self) -> None:
        names = [p.name for p in self.params]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"parameters declared twice: {', '.join(duplicates)}")
        if self.settings_type is not None:
            for p in self.params:
                if p.field is not None:
                    field_default(self.settings_type, p.field)  # AttributeError if misspelt

    def __iter__(self) -> Iterator[Param]:
        return iter(self.params)

    def __len__(self) -> int:
        return len(self.params)

    def __getitem__(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    def __contains__(self, name: object) -> bool:
        return any(p.name == name for p in self.params)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    def defaults(self) -> dict[str, ParamValue]:
        return {p.name: p.default for p in self.params}

    def settings(self, values: Mapping[str, Any], base: Any = None) -> Any:
        """The settings dataclass with every field row's value from ``values`` (by ROS name).

        Rows missing from ``values`` keep ``base``'s value (default: the dataclass's own). The
        dataclass's ``__post_init__`` checks still run, so a refused combination raises there.
        """
        if self.settings_type is None:
            raise TypeError("this table fills no settings dataclass")
        out = self.settings_type() if base is None else base
        try:
            for p in self.params:
                if p.field is not None and p.name in values:
                    value = values[p.name]
                    if p.none_value is not None and value == p.none_value:
                        value = None
                    out = _replace_path(out, p.field.split("."), value)
        except ValueError as err:
            raise ValueError(self.in_ros_names(str(err))) from err
        return out

    def in_ros_names(self, text: str) -> str:
        """``text`` (a dataclass's refusal) with each field named as its ROS parameter.

        Choice values are left alone ('percentile' is an aggregation as well as a field).
        """
        words = {c for p in self.params for c in (p.choices or ())}
        for p in self.params:
            leaf = p.field.rsplit(".", 1)[-1] if p.field else None
            if leaf and leaf != p.name and leaf not in words:
                text = re.sub(rf"(?<![\w.]){re.escape(leaf)}\b", p.name, text)
        return text

    def values_of(self, settings: Any) -> dict[str, ParamValue]:
        """ROS values of every field row, read from a settings object (the reverse of settings)."""
        out: dict[str, ParamValue] = {}
        for p in self.params:
            if p.field is None:
                continue
            value: Any = settings
            for part in p.field.split("."):
                value = getattr(value, part)
            if value is None:
                if p.none_value is None:
                    raise ValueError(f"{p.name}: the field is None and the row has no none_value")
                out[p.name] = p.none_value
            else:
                out[p.name] = type(p.default)(value)
        return out

    def field_of(self, name: str) -> str | None:
        """The settings field a ROS parameter fills (None for a node-only parameter)."""
        return self[name].field

    def __add__(self, other: ParamTable) -> ParamTable:
        if self.settings_type is not None and other.settings_type is not None:
            raise ValueError("two tables that each fill a dataclass are kept apart")
        for table in (self, other):
            if table.settings_type is None and any(p.field for p in table.params):
                raise ValueError("rows with a field need their table's dataclass")
        return ParamTable(self.params + other.params, self.settings_type or other.settings_type)

    def detached(self) -> ParamTable:
        """The rows without their dataclass, to declare beside another table's (a node fills
        two settings dataclasses); this table's own ``settings()`` still builds its dataclass."""
        return ParamTable(tuple(dataclasses.replace(p, field=None) for p in self.params))

    def only(self, names: Iterable[str]) -> ParamTable:
        keep = set(names)
        return ParamTable(tuple(p for p in self.params if p.name in keep), self.settings_type)


def markdown_rows(params: Iterable[Param]) -> list[str]:
    """Docs table rows: parameter | type | default | range/choices | meaning.

    A read-only parameter's meaning starts with "read-only;" (fixed once the node runs).
    """
    rows = [
        "| parameter | type | default | range/choices | meaning |",
        "| --- | --- | --- | --- | --- |",
    ]
    for p in params:
        meaning = ("read-only; " if p.read_only else "") + p.description.replace("|", "\\|")
        rows.append(
            f"| `{p.name}` | {p.type_name} | {p.default_text()} | {p.range_text()} | {meaning} |"
        )
    return rows


#: QoS policy names a ``qos.<endpoint>.*`` parameter takes (``ros.qos`` maps them to rclpy's)
RELIABILITIES = ("reliable", "best_effort")
DURABILITIES = ("volatile", "transient_local")


def qos_rows(
    endpoint: str, reliability: str, depth: int, durability: str = "volatile"
) -> tuple[Param, Param, Param]:
    """The read-only ``qos.<endpoint>.{reliability,depth,durability}`` rows of one endpoint.

    QoS comes from parameters so that a mismatch with a driver or RViz is fixed without code.
    """
    return (
        Param(
            f"qos.{endpoint}.reliability",
            reliability,
            f"QoS reliability of '{endpoint}'",
            choices=RELIABILITIES,
            read_only=True,
        ),
        Param(
            f"qos.{endpoint}.depth",
            depth,
            f"QoS history depth of '{endpoint}'",
            min_value=1,
            max_value=1000,
            read_only=True,
        ),
        Param(
            f"qos.{endpoint}.durability",
            durability,
            f"QoS durability of '{endpoint}' (transient_local lets late subscribers get the last "
            "message)",
            choices=DURABILITIES,
            read_only=True,
        ),
    )
