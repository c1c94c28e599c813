"""Parameter tables (core.params): defaults come from the dataclass, values round-trip."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from proxmap_ros.core.params import Param, ParamTable, from_field, markdown_rows


@dataclass(frozen=True)
class Inner:
    gain: float = 0.5
    mode: str = "a"


@dataclass(frozen=True)
class Outer:
    inner: Inner = field(default_factory=Inner)
    timeout: float = 1.0
    count: int = 3

    def __post_init__(self) -> None:
        if self.timeout <= 0:
            raise ValueError("timeout must be positive")


TABLE = ParamTable(
    (
        from_field(Outer, "inner.gain", "gain", "how much", min_value=0.0, max_value=1.0),
        from_field(Outer, "inner.mode", "mode", "which", choices=("a", "b")),
        from_field(Outer, "timeout", "timeout_s", "how long", min_value=0.01),
        from_field(Outer, "count", "count", "how many", min_value=1, max_value=10),
        Param("topic", "x", "a node-only parameter", read_only=True),
    ),
    Outer,
)


def test_defaults_are_the_dataclass_fields():
    assert TABLE.defaults() == {
        "gain": 0.5,
        "mode": "a",
        "timeout_s": 1.0,
        "count": 3,
        "topic": "x",
    }
    assert TABLE["count"].type_name == "integer" and TABLE["timeout_s"].type_name == "double"


def test_settings_round_trip_through_ros_names():
    s = TABLE.settings({"gain": 0.25, "mode": "b", "timeout_s": 2, "count": 7, "topic": "y"})
    assert s == Outer(Inner(0.25, "b"), 2.0, 7) and isinstance(s.timeout, float)
    assert TABLE.values_of(s) == {"gain": 0.25, "mode": "b", "timeout_s": 2.0, "count": 7}
    assert TABLE.settings({}) == Outer()


def test_settings_keep_the_dataclass_checks():
    with pytest.raises(ValueError, match="timeout"):
        TABLE.settings({"timeout_s": 0.0})


def test_rows_refuse_what_cannot_be_declared():
    with pytest.raises(ValueError, match="outside its range"):
        Param("p", 5, "d", min_value=0, max_value=1)
    with pytest.raises(ValueError, match="choices"):
        Param("p", "c", "d", choices=("a", "b"))
    with pytest.raises(ValueError, match="declared twice"):
        ParamTable((Param("p", 1, "d"), Param("p", 2, "d")))
    with pytest.raises(AttributeError):
        ParamTable((Param("p", 1, "d", field="nope"),), Outer)


def test_markdown_rows_name_range_and_read_only():
    rows = markdown_rows(TABLE)
    assert rows[0] == "| parameter | type | default | range/choices | meaning |"
    assert "| `gain` | double | 0.5 | [0, 1] | how much |" in rows
    assert "| `mode` | string | `a` | `a` \\| `b` | which |" in rows
    assert "| `topic` | string | `x` | - | read-only; a node-only parameter |" in rows


@dataclass(frozen=True)
class Optional_:
    fov: float | None = None


def test_none_fields_take_a_stand_in_value():
    table = ParamTable((from_field(Optional_, "fov", "fov", "d", none_value=0.0),), Optional_)
    assert table.defaults() == {"fov": 0.0}
    assert table.settings({"fov": 0.0}) == Optional_(None)
    assert table.settings({"fov": 1.5}) == Optional_(1.5)
    assert table.values_of(Optional_(None)) == {"fov": 0.0}
