"""Drawing the collision geometry: obstacles (circles, boxes, walls), the link
capsules and the points of contact. Kept apart from :mod:`armopt.geometry` so
that the distances need no matplotlib; :mod:`armopt.plots` calls these."""

from __future__ import annotations

import numpy as np
from matplotlib.patches import Circle, Polygon

from . import geometry

OBSTACLE_COLOUR = "tab:red"


def capsule_outline(a, b, radius: float, points: int = 16) -> np.ndarray:
    """The outline of the capsule around segment ``a b`` (each (2,)) [m]: shape (2 points + 2, 2)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    d = b - a
    heading = np.arctan2(d[1], d[0]) if np.linalg.norm(d) > 0 else 0.0
    around = np.linspace(-np.pi / 2, np.pi / 2, points)
    cap_b = b + radius * np.stack([np.cos(heading + around), np.sin(heading + around)], axis=-1)
    cap_a = a + radius * np.stack([np.cos(heading + np.pi + around), np.sin(heading + np.pi + around)], axis=-1)
    return np.vstack([cap_b, cap_a])


def draw_obstacles(ax, problem, bound: float):
    """Each obstacle as a filled shape; walls filled up to ``bound`` [m] (the axes' half-width)."""
    for obstacle in problem.obstacles:
        if obstacle.shape == "circle":
            ax.add_patch(Circle(obstacle.center, obstacle.radius, color=OBSTACLE_COLOUR, alpha=0.25))
        elif obstacle.shape == "box":
            ax.add_patch(Polygon(geometry.box_corners(obstacle), closed=True, color=OBSTACLE_COLOUR, alpha=0.25))
        else:
            ax.add_patch(Polygon(_wall_polygon(obstacle, bound), closed=True, color=OBSTACLE_COLOUR, alpha=0.18, hatch="//", lw=0))
            normal, point = np.asarray(obstacle.normal), np.asarray(obstacle.point)
            along = np.array([-normal[1], normal[0]])
            ends = point + np.outer([-3 * bound, 3 * bound], along)
            ax.plot(ends[:, 0], ends[:, 1], color=OBSTACLE_COLOUR, lw=1.2, alpha=0.7)


def _wall_polygon(obstacle, bound: float) -> np.ndarray:
    """The blocked half-plane clipped to a square well beyond the axes."""
    normal, point = np.asarray(obstacle.normal), np.asarray(obstacle.point)
    along = np.array([-normal[1], normal[0]])
    far = 3 * bound
    return np.array([point - far * along, point + far * along, point + far * along - far * normal, point - far * along - far * normal])


def draw_capsules(ax, problem, q, colour="0.5", alpha: float = 0.35, zorder: int = 2):
    """The two link capsules at configuration ``q`` [rad], if the links have a thickness."""
    radius = problem.arm.link_radius
    if not any(radius):
        return
    l1 = problem.arm.lengths[0]
    elbow = l1 * np.array([np.cos(q[0]), np.sin(q[0])])
    tip = problem.arm.fk(q)
    for a, b, r in ((np.zeros(2), elbow, radius[0]), (elbow, tip, radius[1])):
        if r > 0:
            ax.add_patch(Polygon(capsule_outline(a, b, r), closed=True, color=colour, alpha=alpha, lw=0, zorder=zorder))


def mark_contacts(ax, problem, q, tolerance: float | None = None, label: bool = True):
    """A cross at every point where a body comes within ``tolerance`` [m] of an
    obstacle along the configurations ``q`` (n, 2); returns how many. The default,
    0.5 % of the arm's reach, covers the few millimetres by which the swept rows
    and the inflation keep an active contact apart (docs/collision.md)."""
    if tolerance is None:
        tolerance = 5e-3 * sum(problem.arm.lengths)
    points = geometry.contacts(problem, q, tolerance)
    for i, point in enumerate(points):
        ax.plot(*point, "x", color="k", ms=8, mew=2, zorder=5, label="contact" if label and i == 0 else None)
    return len(points)


def capsule_updater(ax, problem, colour="0.6", alpha: float = 0.3):
    """For animations: two capsule patches, and a function ``update(q)`` that moves
    them to configuration ``q`` [rad] (a no-op for links without thickness)."""
    radius = problem.arm.link_radius
    patches = [Polygon(np.zeros((3, 2)), closed=True, color=colour, alpha=alpha, lw=0, zorder=1) for _ in range(2)]
    for patch, r in zip(patches, radius):
        if r > 0:
            ax.add_patch(patch)

    def update(q):
        elbow = problem.arm.lengths[0] * np.array([np.cos(q[0]), np.sin(q[0])])
        for patch, (a, b), r in zip(patches, ((np.zeros(2), elbow), (elbow, problem.arm.fk(q))), radius):
            if r > 0:
                patch.set_xy(capsule_outline(a, b, r))
        return patches

    return update
