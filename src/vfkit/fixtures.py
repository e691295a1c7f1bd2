"""The former name of ``vfkit.presets`` (the presets A1-B2 and their TOML loading): this
module is that one, so code written against ``vfkit.fixtures`` keeps working."""

import sys

import vfkit.presets as _module
from vfkit.presets import *  # noqa: F403 - the names, for type checkers

sys.modules[__name__] = _module
