"""The former name of ``vfkit.mjscene`` (the MuJoCo model of the workspace): this module is
that one, so code written against ``vfkit.scene`` keeps working, with a DeprecationWarning on
import that names the new module. Nothing inside vfkit imports it."""

import sys
import warnings

import vfkit.mjscene as _module
from vfkit.mjscene import *  # noqa: F403 - the names, for type checkers

warnings.warn(
    "vfkit.scene is deprecated: import vfkit.mjscene instead (the same module)",
    DeprecationWarning,
    stacklevel=2,
)
sys.modules[__name__] = _module
