"""armopt: optimal motions for planar two-link arms, planned and proved followable."""

__version__ = "0.1.0"

from .arm import Arm
from .errors import ArmoptError, ProblemError, UnreachableError
from .planner import Plan, solve
from .problem import Problem, load_problem, parse_problem

__all__ = [
    "Arm",
    "ArmoptError",
    "Plan",
    "Problem",
    "ProblemError",
    "UnreachableError",
    "__version__",
    "load_problem",
    "parse_problem",
    "solve",
]
