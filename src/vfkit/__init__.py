"""vfkit: vector-field-inequality virtual fixtures for robot-aided surgery.

Reimplements Marinho, Ishida et al., "Virtual Fixture Assistance for Suturing in Robot-Aided
Pediatric Endoscopic Surgery", RA-L 2020. SI units (m, s, rad) everywhere inside.
"""

from vfkit import numba_cache as _numba_cache
from vfkit.errors import ConfigError, InputFormatError, NonFiniteInputError, VfkitError

_numba_cache.configure()  # before any compiled function is defined (see vfkit.numba_cache)

__version__ = "0.1.0"
__all__ = ["ConfigError", "InputFormatError", "NonFiniteInputError", "VfkitError", "__version__"]
