"""Exact distances between the arm's link capsules and the obstacles (numpy).

A link is a capsule: the segment base -> elbow (link 1) or elbow -> tip (link 2)
swept by a disk of radius ``arm.link_radius[i]`` [m]. Obstacles are convex
(docs/collision.md): circles, rectangles ("box") and half-planes ("wall").
With ``collision: end-effector`` the only body is the tip point.

Every distance here is *signed*: positive is the gap [m] between the capsule and
the obstacle, negative is minus the penetration depth (the shortest translation
that separates them). These are closed forms, evaluated vectorised over many
configurations; the NLP's smooth separating-line rows (:mod:`armopt.nlp`) are
exact for the same quantity, and the audit checks a plan against it densely.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LINKS = ("link 1", "link 2")
END_EFFECTOR = ("end effector",)


def _rows(p, n) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    return np.broadcast_to(p, (n, 2)) if p.ndim == 1 else p


def segment_point(a, b, p) -> tuple[np.ndarray, np.ndarray]:
    """Distance [m] from points ``p`` to segments ``a b`` and the closest points on
    the segments; all (n, 2) (or (2,)) arrays, broadcast together."""
    a, b, p = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (a, b, p)))
    d = b - a
    length2 = np.einsum("...i,...i->...", d, d)
    safe = np.where(length2 > 0, length2, 1.0)
    t = np.clip(np.einsum("...i,...i->...", p - a, d) / safe, 0.0, 1.0)
    t = np.where(length2 > 0, t, 0.0)
    closest = a + t[..., None] * d
    return np.linalg.norm(p - closest, axis=-1), closest


def _box_frame(obstacle):
    c, s = np.cos(obstacle.angle), np.sin(obstacle.angle)
    axes = np.array([[c, s], [-s, c]])  # rows: the box's own x and y axes
    return np.asarray(obstacle.center, dtype=float), axes, 0.5 * np.asarray(obstacle.size, dtype=float)


def box_corners(obstacle) -> np.ndarray:
    """The rectangle's four corners, anticlockwise: shape (4, 2) [m]."""
    centre, axes, half = _box_frame(obstacle)
    signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)
    return centre + (signs * half) @ axes


def _segment_circle(a, b, r, obstacle):
    distance, closest = segment_point(a, b, obstacle.center)
    centre = np.asarray(obstacle.center, dtype=float)
    offset = closest - centre
    norm = np.linalg.norm(offset, axis=-1, keepdims=True)
    direction = np.where(norm > 0, offset / np.where(norm > 0, norm, 1.0), np.array([1.0, 0.0]))
    return distance - obstacle.radius - r, centre + obstacle.radius * direction


def _segment_wall(a, b, r, obstacle):
    normal = np.asarray(obstacle.normal, dtype=float)
    point = np.asarray(obstacle.point, dtype=float)
    heights = np.stack([(a - point) @ normal, (b - point) @ normal], axis=-1)
    nearer = np.where((heights[:, 0] <= heights[:, 1])[:, None], a, b)
    foot = nearer - ((nearer - point) @ normal)[:, None] * normal
    return heights.min(axis=-1) - r, foot


def _segment_box(a, b, r, obstacle):
    """Signed distance of segments to a rectangle: the Euclidean distance where
    they are apart (attained at a vertex of one of them), else the separating-axis
    overlap along the best of the box's two axes and the segment's normal, which
    for convex polygons is minus the penetration depth."""
    centre, axes, half = _box_frame(obstacle)
    la, lb = (a - centre) @ axes.T, (b - centre) @ axes.T  # in the box's frame
    # Apart: the segment's ends against the box, the box's corners against the segment.
    candidates, witnesses = [], []
    for end in (la, lb):
        inside = np.clip(end, -half, half)
        candidates.append(np.linalg.norm(end - inside, axis=-1))
        witnesses.append(inside)
    corners = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float) * half
    for corner in corners:
        distance, _ = segment_point(la, lb, corner)
        candidates.append(distance)
        witnesses.append(np.broadcast_to(corner, la.shape))
    candidates = np.stack(candidates, axis=-1)
    pick = candidates.argmin(axis=-1)
    euclid = candidates[np.arange(len(pick)), pick]
    witness = np.stack(witnesses, axis=1)[np.arange(len(pick)), pick]
    # Overlapping: separating axes (both signs of each).
    d = lb - la
    length = np.linalg.norm(d, axis=-1, keepdims=True)
    normal = np.where(length > 0, np.stack([-d[:, 1], d[:, 0]], axis=-1) / np.where(length > 0, length, 1.0), np.array([1.0, 0.0]))
    overlap = []
    for u in (np.broadcast_to([1.0, 0.0], la.shape), np.broadcast_to([0.0, 1.0], la.shape), normal):
        support = np.abs(u) @ half
        pa, pb = np.einsum("ij,ij->i", la, u), np.einsum("ij,ij->i", lb, u)
        overlap.append(np.maximum(np.minimum(pa, pb) - support, -np.maximum(pa, pb) - support))
    sat = np.max(np.stack(overlap, axis=-1), axis=-1)
    signed = np.where(sat > 0, euclid, sat)
    return signed - r, centre + witness @ axes


_SHAPES = {"circle": _segment_circle, "box": _segment_box, "wall": _segment_wall}


def segment_distance(a, b, r, obstacle) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance [m] between capsules (segments ``a b``, shape (n, 2), radius
    ``r``) and one obstacle, and a nearest point on the obstacle (n, 2)."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = _rows(b, len(a))
    a = _rows(a, len(b))
    return _SHAPES[obstacle.shape](a, b, float(r), obstacle)


def point_distance(p, obstacle) -> np.ndarray:
    """Signed distance [m] from points ``p`` (n, 2) to an obstacle."""
    p = np.atleast_2d(np.asarray(p, dtype=float))
    return segment_distance(p, p, 0.0, obstacle)[0]


def bodies(problem, q) -> list[tuple[str, np.ndarray, np.ndarray, float]]:
    """The bodies that must keep out of the obstacles at configurations ``q`` (n, 2)
    [rad]: ``(name, a, b, radius)`` with segment ends a, b (n, 2) [m]. Both link
    capsules, or with ``collision: end-effector`` the tip point alone."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    arm = problem.arm
    l1 = arm.lengths[0]
    base = np.zeros((len(q), 2))
    elbow = l1 * np.stack([np.cos(q[:, 0]), np.sin(q[:, 0])], axis=-1)
    tip = arm.fk_many(q)
    if getattr(problem, "collision", "arm") == "end-effector":
        return [(END_EFFECTOR[0], tip, tip, 0.0)]
    radius = getattr(arm, "link_radius", (0.0, 0.0))
    return [(LINKS[0], base, elbow, radius[0]), (LINKS[1], elbow, tip, radius[1])]


def clearances(problem, q) -> np.ndarray:
    """Signed distances [m] of every body to every obstacle: shape (n, bodies, obstacles)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    found = np.full((len(q), 1 if getattr(problem, "collision", "arm") == "end-effector" else 2, len(problem.obstacles)), np.inf)
    for i, (_, a, b, r) in enumerate(bodies(problem, q)):
        for j, obstacle in enumerate(problem.obstacles):
            found[:, i, j] = segment_distance(a, b, r, obstacle)[0]
    return found


def clearance(problem, q) -> np.ndarray:
    """The signed smallest distance [m] over bodies and obstacles, per configuration:
    q shape (n, 2) [rad] -> (n,); +inf without obstacles. Honours ``collision``."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if not problem.obstacles:
        return np.full(len(q), np.inf)
    return clearances(problem, q).min(axis=(1, 2))


@dataclass(frozen=True)
class Contact:
    """Where a motion comes closest to an obstacle: ``clearance`` [m] (signed),
    ``body`` ("link 1", "link 2" or "end effector"), ``obstacle`` (its index),
    ``sample`` (index into the configurations), ``time`` [s] if times were given,
    and ``point``: the nearest point on the obstacle [m]."""

    clearance: float
    body: str
    obstacle: int
    sample: int
    time: float | None
    point: tuple[float, float]

    def describe(self) -> str:
        at = f" at t = {self.time:.3f} s" if self.time is not None else ""
        return f"{self.clearance:.3g} m ({self.body}, obstacles[{self.obstacle}]{at})"


def closest(problem, q, t=None) -> Contact | None:
    """The configuration, body and obstacle of the smallest clearance (None without obstacles)."""
    if not problem.obstacles:
        return None
    q = np.atleast_2d(np.asarray(q, dtype=float))
    found = clearances(problem, q)
    sample, body, obstacle = np.unravel_index(np.argmin(found), found.shape)
    name, a, b, r = bodies(problem, q[sample : sample + 1])[body]
    _, point = segment_distance(a, b, r, problem.obstacles[obstacle])
    return Contact(
        clearance=float(found[sample, body, obstacle]),
        body=name,
        obstacle=int(obstacle),
        sample=int(sample),
        time=None if t is None else float(np.asarray(t)[sample]),
        point=(float(point[0, 0]), float(point[0, 1])),
    )


def contacts(problem, q, tolerance: float = 1e-3) -> list[np.ndarray]:
    """Points on the obstacles [m] that a body touches (clearance <= ``tolerance``)
    at configurations ``q``, for marking in figures: one (2,) array each, per body
    and obstacle at its closest sample."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if not problem.obstacles:
        return []
    found = clearances(problem, q)
    points = []
    for body in range(found.shape[1]):
        for obstacle in range(found.shape[2]):
            sample = int(np.argmin(found[:, body, obstacle]))
            if found[sample, body, obstacle] <= tolerance:
                _, a, b, r = bodies(problem, q[sample : sample + 1])[body]
                points.append(segment_distance(a, b, r, problem.obstacles[obstacle])[1][0])
    return points


def separating_line(a, b, obstacle) -> tuple[np.ndarray, float]:
    """A separating line for one segment ``a b`` (each (2,)) and an obstacle: its
    unit normal ``n`` (2,), pointing from the obstacle to the segment, and its
    offset ``beta`` [m] (``n . x = beta``), midway between the two.
    Used to initialise the NLP's separation variables; where they overlap, the
    normal of the least penetration."""
    a2, b2 = np.atleast_2d(a), np.atleast_2d(b)
    _, witness = segment_distance(a2, b2, 0.0, obstacle)
    _, on_segment = segment_point(a2, b2, witness)
    direction = (on_segment - witness)[0]
    if obstacle.shape == "wall":
        direction = np.asarray(obstacle.normal, dtype=float)
    elif obstacle.shape == "circle":
        direction = on_segment[0] - np.asarray(obstacle.center, dtype=float)
    elif np.linalg.norm(direction) < 1e-9 or segment_distance(a2, b2, 0.0, obstacle)[0][0] < 0:
        direction = _least_penetration_axis(a2[0], b2[0], obstacle)
    norm = np.linalg.norm(direction)
    n = direction / norm if norm > 0 else np.array([1.0, 0.0])
    low = min(n @ np.asarray(a, dtype=float), n @ np.asarray(b, dtype=float))
    if obstacle.shape == "box":
        high = max(box_corners(obstacle) @ n)
    elif obstacle.shape == "circle":
        high = n @ np.asarray(obstacle.center, dtype=float) + obstacle.radius
    else:
        high = n @ np.asarray(obstacle.point, dtype=float)
    return n, float(0.5 * (low + high))


def _least_penetration_axis(a, b, obstacle) -> np.ndarray:
    centre, axes, half = _box_frame(obstacle)
    d = b - a
    candidates = [axes[0], -axes[0], axes[1], -axes[1]]
    if np.linalg.norm(d) > 0:
        normal = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        candidates += [normal, -normal]
    corners = box_corners(obstacle)
    gaps = [min(u @ a, u @ b) - max(corners @ u) for u in candidates]
    return candidates[int(np.argmax(gaps))]


def link1_sweep_clear(problem, q1_from: float, q1_to: float, step: float = 2e-3) -> bool:
    """Whether link 1 can turn from angle ``q1_from`` to ``q1_to`` [rad] at all.

    Link 1 pivots at the base, so whatever the motion, it passes every angle
    between the two; if its capsule meets an obstacle at one of them (sampled
    every ``step`` rad), no collision-free motion links these two angles and
    the other way round (another turn of the goal) is the only class left.
    Always true with ``collision: end-effector``.
    """
    if getattr(problem, "collision", "arm") == "end-effector" or not problem.obstacles:
        return True
    low, high = sorted((float(q1_from), float(q1_to)))
    angles = np.linspace(low, high, max(2, int(np.ceil((high - low) / step)) + 1))
    ends = problem.arm.lengths[0] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    base = np.zeros_like(ends)
    radius = getattr(problem.arm, "link_radius", (0.0, 0.0))[0]
    return all(segment_distance(base, ends, radius, o)[0].min() >= 0 for o in problem.obstacles)
