"""The compiled row types: one module each, one ``register_row_type`` call each.

A row type is a numba ``geometry`` function (an arm's geometry in; the distance, the
coefficient blocks of the row's arms and the residual out) with a named parameter schema
(``vfkit.rowtypes.base``). The kernel (``vfkit.kernel._row_geometry``), the Python packing
(``RowType.pack``) and the reference path (``RowType.evaluate``) all come from it.

=================== =================================================== =========================
module              row                                                 used by
=================== =================================================== =========================
``line_point``      shaft line to a point (moving, or arm b's tooltip)  LinePoint, EntrySphere,
                                                                        LVFCylinder, PointLine
                                                                        (other_arm), the guidance
                                                                        term
``entry_speed``     lateral shaft speed at the incision point           EntryPointSpeed
``segment_segment`` two shaft segments                                  SegmentSegment, ShaftShaft
``point_plane``     tooltip to a moving plane                           PointPlane, TooltipPlane,
                                                                        MovingPlaneSide
``point_point``     tooltip to a point (moving, or arm b's tooltip)     PointPoint
``point_line``      tooltip to a moving workspace line                  PointLine
``plane_point``     the shaft's plane to a point (or arm b's tooltip)   PlanePoint, LVFPlane
``line_line``       shaft line to a line (moving, or arm b's shaft)     LineLine
=================== =================================================== =========================
"""

from vfkit.rowtypes import (
    entry_speed,
    line_line,
    line_point,
    plane_point,
    point_line,
    point_plane,
    point_point,
    segment_segment,
)
from vfkit.rowtypes.base import (
    FIRST_EXTERN_CODE,
    ROW_TYPES,
    ROW_TYPES_BY_CODE,
    Param,
    RowType,
    offsets,
    register_row_type,
)

LINE_POINT = line_point.ROW
ENTRY_SPEED = entry_speed.ROW
SEGMENT_SEGMENT = segment_segment.ROW
POINT_PLANE = point_plane.ROW
POINT_POINT = point_point.ROW
POINT_LINE = point_line.ROW
PLANE_POINT = plane_point.ROW
LINE_LINE = line_line.ROW

__all__ = [
    "ENTRY_SPEED",
    "FIRST_EXTERN_CODE",
    "LINE_LINE",
    "LINE_POINT",
    "PLANE_POINT",
    "POINT_LINE",
    "POINT_PLANE",
    "POINT_POINT",
    "ROW_TYPES",
    "ROW_TYPES_BY_CODE",
    "SEGMENT_SEGMENT",
    "Param",
    "RowType",
    "offsets",
    "register_row_type",
]
