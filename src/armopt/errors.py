"""Exceptions that armopt raises for bad input."""


class ArmoptError(Exception):
    """Base class of armopt's input errors."""


class UnreachableError(ArmoptError, ValueError):
    """A Cartesian point lies outside the arm's reachable annulus."""


class ProblemError(ArmoptError, ValueError):
    """A problem file is malformed; the message names the file and the key path."""


class BatchError(ArmoptError):
    """A batch cannot start: its output folder is locked by another batch, or its
    inputs are too many or none."""
