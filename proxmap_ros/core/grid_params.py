"""The grid geometry parameters every grid-producing or grid-reading node shares.

``grid.size`` and ``grid.extent`` rather than the resolution, because that is how a grid is
described to a person (256 cells over 5 m); the defaults are the paper's grid
(``core.grid.PROXIMAL_GRID``), the one the shipped models are trained on. The rows fill no
dataclass (the extent is not a field of ``GridGeometry``): ``geometry_of`` builds it, so the
table can join a node's table that fills its sensor model.
"""

from __future__ import annotations

from typing import Any, Mapping

from .grid import PROXIMAL_GRID, GridGeometry
from .params import Param, ParamTable

__all__ = ["GRID_PARAMETERS", "geometry_of"]

GRID_PARAMETERS = ParamTable(
    (
        Param(
            "grid.size",
            PROXIMAL_GRID.size,
            "cells per side of the square grid (the shipped models are trained on the default)",
            min_value=8,
            max_value=4096,
            read_only=True,
        ),
        Param(
            "grid.extent",
            PROXIMAL_GRID.extent,
            "side length of the grid [m]",
            min_value=0.1,
            max_value=100.0,
            read_only=True,
        ),
        Param(
            "grid.origin_x",
            PROXIMAL_GRID.origin_x,
            "base_link x of the grid's near edge [m]",
            min_value=-100.0,
            max_value=100.0,
            read_only=True,
        ),
        Param(
            "grid.origin_y",
            PROXIMAL_GRID.origin_y,
            "base_link y of the grid's right edge [m]",
            min_value=-100.0,
            max_value=100.0,
            read_only=True,
        ),
    )
)


def geometry_of(values: Mapping[str, Any]) -> GridGeometry:
    """The geometry the declared ``grid.*`` values describe."""
    size = int(values["grid.size"])
    return GridGeometry(
        size=size,
        resolution=float(values["grid.extent"]) / size,
        origin_x=float(values["grid.origin_x"]),
        origin_y=float(values["grid.origin_y"]),
    )
