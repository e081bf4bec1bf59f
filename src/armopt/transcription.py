r"""Direct collocation transcriptions of the arm's optimal control problem.

A transcription is a strategy chosen by name (:func:`get`): ``trapezoidal``,
``hermite-simpson`` or ``radau``. Each one says, for one mesh interval of
length ``h`` (normalised time ``s`` in [0, 1]), which variables the interval
owns, which collocation equations tie them to the dynamics ``xdot = f(x, u)``
(docs/transcription.md), how the effort ``\int tau^T tau dt`` is integrated, and how
its solution is interpolated between the nodes.

The NLP is laid out stage by stage: stage ``k`` holds its stage state ``s_k``
(the node state ``x_k``, for trapezoidal and Hermite-Simpson also the node
torque and acceleration, and a free duration ``T_k``), then the stage's other
variables ``w_k`` (midpoint or collocation points, and the next node's blocks).
For IPOPT (compact) the next node's blocks are the next stage's own variables;
for fatrop (stage-wise) they are copies, or the scheme's rule solved for the
next node (:meth:`Scheme.next_node`), tied to the next stage by the explicit
gap-closing equality ``s_{k+1} = next(s_k, w_k)`` (docs/transcription.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


NX, NU = 4, 2  # state [q1, q2, qd1, qd2], motor torques [tau1, tau2]


@dataclass(frozen=True)
class Component:
    """A block of variables inside a stage. ``kind`` is ``state`` (x, 4 entries),
    ``torque`` (tau, 2), ``accel`` (qdd, 2) or ``duration``; ``offset`` is its
    normalised time in the interval (0 at the node, 1 at the next node);
    ``copy`` marks a copy of a block of the next stage, tied to it by the
    gap-closing equality."""

    name: str
    kind: str
    size: int
    offset: float = 0.0
    copy: bool = False


def _rate(x, a):
    """``xdot = (qd, qdd)``: linear in the variables, the dynamics live elsewhere."""
    return ca.vertcat(x[2:4], a)


class Scheme:
    """Base class of the collocation schemes (the strategy interface).

    The dynamics enter in implicit form: each collocation point ``(x, tau, qdd)``
    carries the residual ``M(q) qdd + c(q, qd) + G(q) - S tau = 0`` (added by the
    NLP builder), and the scheme's own equations are linear in the states and
    accelerations. This keeps the Hessian of the Lagrangian small and cheap.
    """

    name: str = ""
    #: Order of accuracy of the state (and cost) as the mesh is refined.
    order: int = 0

    def __init__(self, degree: int | None = None):
        self.degree = degree

    def stage_state(self) -> list[Component]:
        """Blocks of the stage state ``s_k`` (before the duration, if free)."""
        raise NotImplementedError

    def stage_controls(self) -> list[Component]:
        """Blocks of the stage's other variables ``w_k``."""
        raise NotImplementedError

    def collocation(self, v, h, next_given: bool = False, midpoint_given: bool = False) -> list:
        """Equality residuals of one interval (all == 0); ``v`` maps block names to
        symbols. With ``next_given`` the next node state is :meth:`next_node`'s
        expression, and the rule that defines it is left out; with
        ``midpoint_given`` the midpoint state is :meth:`midpoint_rule`'s
        expression, and its row is left out."""
        raise NotImplementedError

    #: ``midpoint_rule(v, h)``: the interior state as an expression of the
    #: interval's end states and rates, for schemes that define it so
    #: (Hermite-Simpson's compressed form); None for the others
    midpoint_rule = None

    #: whether :meth:`next_node` solves the scheme's rule for the next node
    solves_next_node = False

    def next_node(self, v, h):
        """The next node state as an explicit expression of this stage's
        variables, where the scheme's rule can be solved for it."""
        raise NotImplementedError

    def effort(self, v, h):
        """The interval's quadrature of the integral of ``tau^T tau`` dt."""
        raise NotImplementedError

    def next_state_names(self) -> list[str]:
        """The stage blocks that are the next stage state's blocks, in their order."""
        raise NotImplementedError

    def triples(self) -> list[tuple[str, str, str]]:
        """Every (state, torque, accel) block triple of a stage, copies included."""
        raise NotImplementedError

    def points(self, v, last: bool) -> list[tuple[str, str, str]]:
        """The collocation points the stage owns, as names of (state, torque, accel) blocks.

        The dynamics residual and the path constraints (elbow, obstacles) hold there.
        """
        raise NotImplementedError

    #: whether the torque at the interval's start (s = 0) is itself a variable
    torque_at_node = True

    def state_coefficients(self, v, h) -> list:
        """Monomial coefficients in ``s`` of the interval's state polynomial x(s),
        lowest power first (each a 4-vector); linear in the stage's variables."""
        raise NotImplementedError

    def torque_coefficients(self, v) -> list:
        """Monomial coefficients in ``s`` of the interval's torque polynomial tau(s)."""
        raise NotImplementedError


def _lagrange_coefficients(nodes, values) -> list:
    """Monomial coefficients of the polynomial through ``(nodes[i], values[i])``."""
    basis = _lagrange_to_monomial(nodes)
    return [sum(basis[i, r] * values[r] for r in range(len(values))) for i in range(len(values))]


def bernstein(coefficients: list) -> list:
    """Bernstein coefficients on [0, 1] of a polynomial given by monomial ones.

    The polynomial lies in the convex hull of its Bernstein coefficients, so
    bounding them bounds the polynomial everywhere on the interval.
    """
    from math import comb

    n = len(coefficients) - 1
    return [sum(comb(k, i) / comb(n, i) * coefficients[i] for i in range(k + 1)) for k in range(n + 1)]


def _lagrange_to_monomial(nodes: np.ndarray) -> np.ndarray:
    """Matrix ``A`` with ``coeffs = A @ values`` for the polynomial through ``nodes``."""
    return np.linalg.inv(np.vander(nodes, increasing=True))


_NODE = [Component("x", "state", NX), Component("u", "torque", NU), Component("a", "accel", NU)]
_NEXT = [
    Component("xn", "state", NX, 1.0, copy=True),
    Component("un", "torque", NU, 1.0, copy=True),
    Component("an", "accel", NU, 1.0, copy=True),
]


class Trapezoidal(Scheme):
    """Trapezoidal collocation: ``x_{k+1} = x_k + h/2 (f_k + f_{k+1})``, torques
    linear in time, effort by the trapezoid rule. Second order."""

    name = "trapezoidal"
    order = 2
    solves_next_node = True

    def stage_state(self):
        return list(_NODE)

    def stage_controls(self):
        return list(_NEXT)

    def collocation(self, v, h, next_given=False, midpoint_given=False):
        if next_given:
            return []
        return [v["xn"] - v["x"] - h / 2 * (_rate(v["x"], v["a"]) + _rate(v["xn"], v["an"]))]

    def next_node(self, v, h):
        # The trapezoid rule solved for the next node: rates first, then angles.
        qd = v["x"][2:] + h / 2 * (v["a"] + v["an"])
        return ca.vertcat(v["x"][:2] + h / 2 * (v["x"][2:] + qd), qd)

    def effort(self, v, h):
        return h / 2 * (ca.sumsqr(v["u"]) + ca.sumsqr(v["un"]))

    def next_state_names(self):
        return ["xn", "un", "an"]

    def triples(self):
        return [("x", "u", "a"), ("xn", "un", "an")]

    def points(self, v, last):
        return [("x", "u", "a")]

    def state_coefficients(self, v, h):
        f0, f1 = h * _rate(v["x"], v["a"]), h * _rate(v["xn"], v["an"])
        # x(s) = x0 + s f0 + s^2/2 (f1 - f0): its slope is linear, as the scheme assumes.
        return [v["x"], f0, (f1 - f0) / 2]

    def torque_coefficients(self, v):
        return [v["u"], v["un"] - v["u"]]


class HermiteSimpson(Scheme):
    """Hermite-Simpson collocation with midpoint torques:
    ``x_m = (x_k + x_{k+1})/2 + h/8 (f_k - f_{k+1})``,
    ``x_{k+1} = x_k + h/6 (f_k + 4 f_m + f_{k+1})``; torques quadratic in time,
    effort by Simpson's rule. Fourth order. In separated form ``x_m`` is a
    variable and the first equation a row; in compressed form
    (``Structure.compressed``) it is that expression."""

    name = "hermite-simpson"
    order = 4
    solves_next_node = True

    def stage_state(self):
        return list(_NODE)

    def stage_controls(self):
        return [
            Component("xm", "state", NX, 0.5),
            Component("um", "torque", NU, 0.5),
            Component("am", "accel", NU, 0.5),
        ] + _NEXT

    def midpoint_rule(self, v, h):
        """The Hermite cubic's midpoint: the compressed form's ``x_m``."""
        return (v["x"] + v["xn"]) / 2 + h / 8 * (_rate(v["x"], v["a"]) - _rate(v["xn"], v["an"]))

    def collocation(self, v, h, next_given=False, midpoint_given=False):
        fk, fm, fn = _rate(v["x"], v["a"]), _rate(v["xm"], v["am"]), _rate(v["xn"], v["an"])
        rows = [] if midpoint_given else [v["xm"] - self.midpoint_rule(v, h)]
        return rows if next_given else rows + [v["xn"] - v["x"] - h / 6 * (fk + 4 * fm + fn)]

    def next_node(self, v, h):
        # Simpson's rule for the rates; for the angles, Simpson's rule with the
        # Hermite midpoint rate substituted. Together they equal the two
        # collocation equations when x_m is the Hermite midpoint.
        x, a, am, an = v["x"], v["a"], v["am"], v["an"]
        qd = x[2:] + h / 6 * (a + 4 * am + an)
        q = x[:2] + h / 2 * (x[2:] + qd) + h**2 / 12 * (a - an)
        return ca.vertcat(q, qd)

    def effort(self, v, h):
        return h / 6 * (ca.sumsqr(v["u"]) + 4 * ca.sumsqr(v["um"]) + ca.sumsqr(v["un"]))

    def next_state_names(self):
        return ["xn", "un", "an"]

    def triples(self):
        return [("x", "u", "a"), ("xm", "um", "am"), ("xn", "un", "an")]

    def points(self, v, last):
        return [("x", "u", "a")] if last else [("x", "u", "a"), ("xm", "um", "am")]

    def state_coefficients(self, v, h):
        x0, x1 = v["x"], v["xn"]
        f0, f1 = h * _rate(x0, v["a"]), h * _rate(x1, v["an"])
        # The cubic Hermite through (x0, f0) and (x1, f1); its midpoint is x_m.
        return [x0, f0, 3 * (x1 - x0) - 2 * f0 - f1, 2 * (x0 - x1) + f0 + f1]

    def torque_coefficients(self, v):
        return _lagrange_coefficients([0.0, 0.5, 1.0], [v["u"], v["um"], v["un"]])


class Radau(Scheme):
    """Legendre-Gauss-Radau orthogonal collocation of degree ``d``: the state is
    the polynomial of degree ``d`` through the node and ``d`` Radau points (the
    last one is the next node), the dynamics hold at the Radau points, the
    torques are the polynomial of degree ``d - 1`` through them, and the effort
    is Radau quadrature (exact for that polynomial). Order ``2d - 1``.

    Each interval's torque polynomial is its own, so the torque jumps at the
    nodes. With ``continuous_torque`` (for ``limits.torque_rate``) the stage state
    also holds ``u0``, the torque at the interval's start, which is the previous
    interval's torque at its end (its last Radau point, the node), and a row ties
    the interval's polynomial at ``s = 0`` to it: a continuous torque."""

    name = "radau"

    def __init__(self, degree: int | None = 3, continuous_torque: bool = False):
        super().__init__(3 if degree is None else int(degree))
        self.continuous_torque = continuous_torque
        d = self.degree
        self.order = 2 * d - 1
        self.points_s = np.asarray(ca.collocation_points(d, "radau"))
        nodes = np.concatenate([[0.0], self.points_s])
        self.state_basis = _lagrange_to_monomial(nodes)  # coeffs = basis @ values
        powers = np.arange(d + 1)
        # derivative[j, r] = dL_r/ds at the j-th Radau point
        slope = np.array([[i * s ** (i - 1) if i else 0.0 for i in powers] for s in self.points_s])
        self.derivative = slope @ self.state_basis
        self.control_basis = _lagrange_to_monomial(self.points_s)
        # Quadrature weights: integrals over [0, 1] of the Lagrange basis through the points.
        self.weights = (1.0 / np.arange(1, d + 1)) @ self.control_basis

    def stage_state(self):
        return [Component("x", "state", NX)] + ([Component("u0", "torque", NU)] if self.continuous_torque else [])

    def stage_controls(self):
        d = range(1, self.degree + 1)
        s = self.points_s
        return (
            [Component(f"X{j}", "state", NX, s[j - 1]) for j in d]
            + [Component(f"U{j}", "torque", NU, s[j - 1]) for j in d]
            + [Component(f"A{j}", "accel", NU, s[j - 1]) for j in d]
        )

    def collocation(self, v, h, next_given=False, midpoint_given=False):
        d = self.degree
        states = [v["x"]] + [v[f"X{j}"] for j in range(1, d + 1)]
        rows = [
            sum(self.derivative[j, r] * states[r] for r in range(d + 1)) - h * _rate(states[j + 1], v[f"A{j + 1}"])
            for j in range(d)
        ]
        if self.continuous_torque:  # tau(0) = u0, the previous interval's torque at the node
            rows.append(sum(self.control_basis[0, r] * v[f"U{r + 1}"] for r in range(d)) - v["u0"])
        return rows

    def effort(self, v, h):
        return h * sum(w * ca.sumsqr(v[f"U{j + 1}"]) for j, w in enumerate(self.weights))

    def next_state_names(self):
        return [f"X{self.degree}"] + ([f"U{self.degree}"] if self.continuous_torque else [])

    def triples(self):
        return [(f"X{j}", f"U{j}", f"A{j}") for j in range(1, self.degree + 1)]

    def points(self, v, last):
        return [] if last else [(f"X{j}", f"U{j}", f"A{j}") for j in range(1, self.degree + 1)]

    torque_at_node = False

    def state_coefficients(self, v, h):
        d = self.degree
        return _lagrange_coefficients(np.concatenate([[0.0], self.points_s]), [v["x"]] + [v[f"X{j}"] for j in range(1, d + 1)])

    def torque_coefficients(self, v):
        return _lagrange_coefficients(self.points_s, [v[f"U{j}"] for j in range(1, self.degree + 1)])


SCHEMES = {cls.name: cls for cls in (Trapezoidal, HermiteSimpson, Radau)}
METHODS = tuple(SCHEMES)


def get(method: str, degree: int | None = None, continuous_torque: bool = False) -> Scheme:
    """The transcription strategy called ``method``. ``continuous_torque`` makes
    Radau's torque continuous at the nodes (the other schemes' torques are)."""
    try:
        cls = SCHEMES[method]
    except KeyError:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}") from None
    return cls(degree, continuous_torque) if cls is Radau else cls()
