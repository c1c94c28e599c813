"""Declaring a node's parameters: descriptors with ranges and choices, chain defaults,
read-only start-up parameters.
"""

from __future__ import annotations

import contextlib
import contextvars
from typing import Any, Iterable, Iterator, Mapping

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.params import Param
from .errors import StartupError


def as_parameters(values: dict[str, Any] | Iterable[Parameter] | None) -> list[Parameter]:
    """Parameter overrides given as a dict (composition, tests) or as rclpy Parameters."""
    if values is None:
        return []
    if isinstance(values, dict):
        return [Parameter(name, value=value) for name, value in values.items()]
    return list(values)


_DEFAULTS: contextvars.ContextVar[Mapping[str, Any]] = contextvars.ContextVar(
    "proxmap_parameter_defaults", default={}
)


@contextlib.contextmanager
def parameter_defaults(values: Mapping[str, Any] | None) -> Iterator[None]:
    """Nodes built inside this block take ``values`` as their parameter defaults.

    This is how a chain launcher (composition, the demo) applies what an input implies
    (``inputs.PROFILES``: the laser model's field of view, its model file) without taking the
    last word from the user: unlike ``parameter_overrides``, which rclpy ranks above the command
    line, a default here still loses to ``--ros-args -p`` and ``--params-file``.
    """
    token = _DEFAULTS.set(dict(values or {}))
    try:
        yield
    finally:
        _DEFAULTS.reset(token)


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    *,
    min_value=None,
    max_value=None,
    choices: Iterable[str] | None = None,
    read_only: bool = False,
) -> Any:
    """Declare a parameter with a descriptor (shown by ``ros2 param describe``) and return its
    value.

    Numeric ranges go into the descriptor, so rclpy itself refuses out-of-range values at start-up
    and at every later set. ``choices`` are checked here and named in the error. A default given
    by ``parameter_defaults`` replaces ``default``.
    """
    default = _DEFAULTS.get().get(name, default)
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if choices is not None:
        choices = list(choices)
        desc.additional_constraints = "one of: " + ", ".join(choices)
    if min_value is not None or max_value is not None:
        if isinstance(default, bool):
            raise TypeError("ranges make no sense for booleans")
        if isinstance(default, int):
            desc.integer_range = [
                IntegerRange(
                    from_value=int(min_value if min_value is not None else -(2**31)),
                    to_value=int(max_value if max_value is not None else 2**31 - 1),
                    step=0,
                )
            ]
        else:
            desc.floating_point_range = [
                FloatingPointRange(
                    from_value=float(min_value if min_value is not None else -1e300),
                    to_value=float(max_value if max_value is not None else 1e300),
                    step=0.0,
                )
            ]
    try:
        if node.has_parameter(name):  # a managed node configured again after cleanup
            value = node.get_parameter(name).value
        else:
            value = node.declare_parameter(name, default, desc).value
    except Exception as err:  # rclpy raises several types for out-of-range / wrong-type overrides
        raise StartupError(f"parameter '{name}': {err}") from err
    if choices is not None:
        if value not in choices:
            raise StartupError(
                f"parameter '{name}' is {value!r}; it must be one of {', '.join(choices)}"
            )
        _choices_of(node)[name] = tuple(choices)
    return value


def _choices_of(node: Node) -> dict[str, tuple[str, ...]]:
    """The node's choice parameters, checked by one on-set callback at every later set.

    rclpy's descriptors know ranges but not choices: without this, ``ros2 param set /speed_governor
    no_plan_behavior bogus`` would succeed at run time although the same value is refused at
    start-up.
    """
    choices = getattr(node, "_proxmap_choices", None)
    if choices is None:
        choices = {}
        setattr(node, "_proxmap_choices", choices)

        def check(params) -> SetParametersResult:
            for p in params:
                allowed = choices.get(p.name)
                if allowed is not None and p.value not in allowed:
                    return SetParametersResult(
                        successful=False,
                        reason=f"'{p.name}' is {p.value!r}; it "
                        f"must be one of {', '.join(allowed)}",
                    )
            return SetParametersResult(successful=True)

        node.add_on_set_parameters_callback(check)
    return choices


def declare_param(node: Node, param: Param) -> Any:
    """Declare one row of a parameter table (``core.params``) and return its value."""
    return declare(
        node,
        param.name,
        param.default,
        param.description,
        min_value=param.min_value,
        max_value=param.max_value,
        choices=param.choices,
        read_only=param.read_only,
    )


def declare_table(node: Node, table: Iterable[Param]) -> dict[str, Any]:
    """Declare every row of a parameter table; their values by name."""
    return {param.name: declare_param(node, param) for param in table}
