"""vfkit: vector-field-inequality virtual fixtures for robot-aided surgery.

Reimplements Marinho, Ishida et al., "Virtual Fixture Assistance for Suturing in Robot-Aided
Pediatric Endoscopic Surgery", RA-L 2020. SI units (m, s, rad) everywhere inside.
"""

from vfkit.errors import ConfigError, InputFormatError, NonFiniteInputError, VfkitError

__version__ = "0.1.0"
__all__ = ["ConfigError", "InputFormatError", "NonFiniteInputError", "VfkitError", "__version__"]
