"""armopt: optimal motions for planar two-link arms, planned and proved followable."""

__version__ = "0.1.0"

from .arm import Arm
from .errors import ArmoptError, ProblemError, UnreachableError

__all__ = ["Arm", "ArmoptError", "ProblemError", "UnreachableError", "__version__"]
