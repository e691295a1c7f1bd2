"""The infant-thorax workspace geometry: cavity, entry points, robot bases, start pose.

Pure geometry (no MuJoCo): ``vfkit.mjscene`` builds the MuJoCo model from it. World frame:
origin at the suture site, z up, x from R1's side to R2's side. Millimetres never appear.

The modules: ``build`` (``Workspace``, ``ArmPlacement``, ``build_workspace``), ``record`` (the
workspace as plain data, as trial logs record it; the arms' servos), ``table`` (the
``[workspace]`` TOML table and the files that hold one), ``arms`` (an arm's table) and
``keys`` (the table's keys and value checks). The cavity itself is ``vfkit.anatomy.Thorax``.
Every name is handed on here.
"""

from vfkit.anatomy import Thorax
from vfkit.workspace.build import (
    DEFAULT_DIRECTIONS,
    DEFAULT_Q_SEED,
    START_ANGLE_TOL_RAD,
    START_TIP_TOL_M,
    ArmPlacement,
    Workspace,
    build_workspace,
)
from vfkit.workspace.record import (
    chain_from_dict,
    chain_to_dict,
    has_servo,
    servo_models,
    with_servos,
    workspace_from_dict,
    workspace_to_dict,
)
from vfkit.workspace.table import (
    FAR_BASE_M,
    FAR_POINT_M,
    load_workspace,
    named_workspace,
    resolve_workspace,
    workspace_from_table,
)

__all__ = [
    "DEFAULT_DIRECTIONS",
    "DEFAULT_Q_SEED",
    "FAR_BASE_M",
    "FAR_POINT_M",
    "START_ANGLE_TOL_RAD",
    "START_TIP_TOL_M",
    "ArmPlacement",
    "Thorax",
    "Workspace",
    "build_workspace",
    "chain_from_dict",
    "chain_to_dict",
    "has_servo",
    "load_workspace",
    "named_workspace",
    "resolve_workspace",
    "servo_models",
    "with_servos",
    "workspace_from_dict",
    "workspace_from_table",
    "workspace_to_dict",
]
