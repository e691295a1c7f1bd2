"""The former name of ``vfkit.presets`` (the presets A1-B2 and their TOML loading): this
module is that one, so code written against ``vfkit.fixtures`` keeps working, with a
DeprecationWarning on import that names the new module. Nothing inside vfkit imports it."""

import sys
import warnings

import vfkit.presets as _module
from vfkit.presets import *  # noqa: F403 - the names, for type checkers

warnings.warn(
    "vfkit.fixtures is deprecated: import vfkit.presets instead (the same module)",
    DeprecationWarning,
    stacklevel=2,
)
sys.modules[__name__] = _module
