"""A plan's trajectory as the collocation scheme's own piecewise polynomials."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PiecewisePolynomial:
    """Values on ``[breaks[k], breaks[k+1]]`` are ``sum_i coeffs[k, i] s^i`` with
    ``s = (t - breaks[k]) / h_k`` in [0, 1]. ``coeffs``: shape (N, degree + 1, dim)."""

    breaks: np.ndarray
    coeffs: np.ndarray

    def _locate(self, t):
        t = np.clip(np.asarray(t, dtype=float), self.breaks[0], self.breaks[-1])
        k = np.clip(np.searchsorted(self.breaks, t, side="right") - 1, 0, len(self.breaks) - 2)
        h = self.breaks[k + 1] - self.breaks[k]
        return k, (t - self.breaks[k]) / h, h

    def __call__(self, t) -> np.ndarray:
        """Values at times ``t`` (clipped to the interval): shape (len(t), dim)."""
        k, s, _ = self._locate(np.atleast_1d(t))
        c = self.coeffs[k]
        out = c[:, -1]
        for i in range(c.shape[1] - 2, -1, -1):
            out = out * s[:, None] + c[:, i]
        return out

    def at_breaks(self) -> np.ndarray:
        """The values at the breaks, shape (N + 1, dim): each interval's own
        polynomial at its start, and the last one at its end (what calling the
        polynomial at ``breaks`` gives, without locating the times)."""
        return np.vstack([self.coeffs[:, 0], self(self.breaks[-1:])])

    def derivative(self, t) -> np.ndarray:
        """Time derivative at ``t``: shape (len(t), dim)."""
        k, s, h = self._locate(np.atleast_1d(t))
        c = self.coeffs[k]
        degree = c.shape[1] - 1
        if degree == 0:
            return np.zeros((len(k), c.shape[2]))
        out = degree * c[:, -1]
        for i in range(degree - 1, 0, -1):
            out = out * s[:, None] + i * c[:, i]
        return out / h[:, None]


@dataclass(frozen=True)
class Trajectory:
    """State and motor-torque interpolants of a plan: the scheme's own polynomials.

    ``state(t)``: shape (n, 4), order [q1, q2, qd1, qd2], units [rad, rad, rad/s,
    rad/s]; ``torque(t)``: shape (n, 2), motor torques [N m].
    """

    state_poly: PiecewisePolynomial
    torque_poly: PiecewisePolynomial

    @property
    def duration(self) -> float:
        return float(self.state_poly.breaks[-1])

    def state(self, t) -> np.ndarray:
        return self.state_poly(t)

    def state_rate(self, t) -> np.ndarray:
        return self.state_poly.derivative(t)

    def torque(self, t) -> np.ndarray:
        return self.torque_poly(t)

    def motion(self, t):
        """The trajectory as a motion to start another solve from (the
        ``sample(t)`` of :func:`armopt.layout.initial_vector`): states,
        accelerations and torques at ``t``, held at its ends outside [0, duration]."""
        t = np.clip(t, 0.0, self.duration)
        return self.state(t), self.state_rate(t)[:, 2:], self.torque(t)

    def sample(self, points_per_interval: int = 10) -> np.ndarray:
        """Times that sample every interval at ``points_per_interval`` points, ends included."""
        breaks = self.state_poly.breaks
        s = np.linspace(0.0, 1.0, points_per_interval + 1)[:-1]
        t = (breaks[:-1, None] + np.diff(breaks)[:, None] * s[None, :]).ravel()
        return np.append(t, breaks[-1])
