"""The former name of ``vfkit.sim.scene`` (the MuJoCo model of the workspace): this module is
that one, so code written against ``vfkit.scene`` keeps working."""

import sys

import vfkit.sim.scene as _module
from vfkit.sim.scene import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
