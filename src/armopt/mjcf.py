"""The arm (and its obstacles) as a MuJoCo model (MJCF), and the map between
armopt's absolute angles and MuJoCo's relative joint angles.

The model (docs/model.md, "MuJoCo"):

- two hinge joints about +z, the arm in the x-y plane, gravity along -y;
- each link a capsule from its joint to the next (its radius ``arm.link_radius``,
  or a visual radius when that is 0), with mass and inertia set explicitly by
  ``<inertial>``: a uniform thin rod, centre of mass at the midpoint, ``m l^2 / 12``
  about the centre of mass, so MuJoCo's dynamics are armopt's exactly;
- a payload (``arm.payload``: mass at the tip, inertia about its centre) folded
  into link 2's ``<inertial>`` (the combined mass, centre and inertia), and a
  sphere drawn at the tip that collides with nothing;
- no joint damping, armature, friction or limits;
- motors that make armopt's motor torques (eq. (A)): ``relative`` actuation is an
  ordinary motor on each joint; ``absolute`` drives link 1 on the shoulder joint
  and link 2 on a fixed tendon ``shoulder + elbow`` (link 2's absolute angle), so
  link 2's motor acts on both joints;
- obstacles as static geoms (a circle is a cylinder along z).

No MuJoCo import is needed to write the file.

Coordinate map (``T`` below): MuJoCo's joint angles are ``qpos = T q`` with
``T = [[1, 0], [-1, 1]]`` (shoulder ``q1``, elbow ``q2 - q1``), the same for
velocities; generalized forces map with the inverse transpose, ``f = T^-T u``,
because power ``u . qd = f . qpos_dot``; and so ``M_mj = T^-T M T^-1``,
``c_mj = T^-T c``, ``G_mj = T^-T G``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

#: ``qpos = T q``: absolute angles to MuJoCo's relative joint angles.
T = np.array([[1.0, 0.0], [-1.0, 1.0]])
#: ``q = T_INV qpos``.
T_INV = np.array([[1.0, 0.0], [1.0, 1.0]])

#: MuJoCo's step: RK4 (4th order, as the builtin simulator) at this or a shorter step [s].
TIMESTEP = 2.5e-4
INTEGRATOR = "RK4"

#: Capsule radius drawn for a link whose ``link_radius`` is 0 (a thin rod) [m];
#: such a capsule is for looks only and collides with nothing.
VISUAL_RADIUS = 0.02

#: Half-height along z of the obstacle geoms [m]; the arm moves in z = 0.
OBSTACLE_HALF_HEIGHT = 0.1


def to_mujoco(q, qd=None):
    """``(qpos, qvel)`` of MuJoCo's relative joints from absolute ``q`` [rad], ``qd`` [rad/s]."""
    qpos = T @ np.asarray(q, dtype=float)
    return qpos, (None if qd is None else T @ np.asarray(qd, dtype=float))


def from_mujoco(qpos, qvel=None):
    """Absolute ``(q, qd)`` from MuJoCo's relative joint ``qpos``, ``qvel``."""
    q = T_INV @ np.asarray(qpos, dtype=float)
    return q, (None if qvel is None else T_INV @ np.asarray(qvel, dtype=float))


def generalized_to_mujoco(u):
    """MuJoCo joint forces ``f = T^-T u`` [N m] of armopt's generalized forces ``u``."""
    return T_INV.T @ np.asarray(u, dtype=float)


def link_radii(arm) -> tuple[float, float]:
    """``arm.link_radius`` where the arm has it (issue 12), else thin rods ``(0, 0)``."""
    radius = getattr(arm, "link_radius", (0.0, 0.0))
    return float(radius[0]), float(radius[1])


def _f(value: float) -> str:
    return repr(float(value))


def _v(*values) -> str:
    return " ".join(_f(v) for v in values)


def _rod_inertial(parent, length: float, mass: float, radius: float):
    # Only the z entry enters the planar dynamics; the x entry (about the rod's
    # axis) is that of a solid cylinder of the drawn radius, so that it is > 0.
    about_axis = 0.5 * mass * max(radius, VISUAL_RADIUS) ** 2
    transverse = mass * length**2 / 12.0
    ET.SubElement(parent, "inertial", pos=_v(length / 2, 0, 0), mass=_f(mass), diaginertia=_v(about_axis, transverse, transverse))


def _link2_with_payload(parent, length: float, mass: float, radius: float, payload):
    """Link 2's ``<inertial>``: the rod and the payload (mass ``mp`` at the tip,
    ``Ip`` about its centre) as one rigid body, by the parallel-axis theorem."""
    mp, ip = (float(v) for v in payload)
    if mp == 0.0 and ip == 0.0:
        return _rod_inertial(parent, length, mass, radius)
    total = mass + mp
    centre = (mass * length / 2 + mp * length) / total
    transverse = mass * length**2 / 12.0 + mass * (length / 2 - centre) ** 2 + mp * (length - centre) ** 2 + ip
    about_axis = 0.5 * mass * max(radius, VISUAL_RADIUS) ** 2 + ip
    ET.SubElement(parent, "inertial", pos=_v(centre, 0, 0), mass=_f(total), diaginertia=_v(about_axis, transverse, transverse))


def _link_geom(parent, name: str, length: float, radius: float, rgba: str):
    attributes = {"name": name, "type": "capsule", "fromto": _v(0, 0, 0, length, 0, 0), "rgba": rgba}
    if radius > 0:
        attributes["size"] = _f(radius)
    else:  # a thin rod: drawn, not collided
        attributes.update(size=_f(VISUAL_RADIUS), contype="0", conaffinity="0")
    ET.SubElement(parent, "geom", attributes)


def _obstacle_geom(parent, index: int, obstacle):
    shape = getattr(obstacle, "shape", "circle")
    name = f"obstacle{index}"
    rgba = "0.8 0.3 0.3 0.6"
    if shape == "circle":
        x, y = obstacle.center
        ET.SubElement(parent, "geom", name=name, type="cylinder", pos=_v(x, y, 0), size=_v(obstacle.radius, OBSTACLE_HALF_HEIGHT), rgba=rgba)
    elif shape == "box":
        x, y = obstacle.center
        width, height = obstacle.size
        ET.SubElement(
            parent, "geom", name=name, type="box", pos=_v(x, y, 0),
            size=_v(width / 2, height / 2, OBSTACLE_HALF_HEIGHT), euler=_v(0, 0, getattr(obstacle, "angle", 0.0)), rgba=rgba,
        )
    elif shape == "wall":
        x, y = obstacle.point
        nx, ny = obstacle.normal
        # A plane's free side is along its local +z: point that at the wall's normal.
        ET.SubElement(parent, "geom", name=name, type="plane", pos=_v(x, y, 0), zaxis=_v(nx, ny, 0), size=_v(0, 0, 0.05), rgba=rgba)
    else:
        raise ValueError(f"obstacles[{index}]: shape {shape!r} has no MJCF geom")


def can_collide(arm, obstacles) -> bool:
    """Whether any geom of the model can touch another: a link of real thickness and an obstacle."""
    return bool(obstacles) and any(r > 0 for r in link_radii(arm))


def model_element(
    arm, obstacles=(), name: str = "armopt", timestep: float = TIMESTEP, torque_limits=None, skip_contacts: bool = False
) -> ET.Element:
    """The MJCF tree of ``arm`` (an :class:`armopt.Arm`) and ``obstacles``.

    ``torque_limits``: (2,) motor torque limits [N m] written as the motors'
    ``ctrlrange``, or None for unlimited motors. ``skip_contacts`` turns off
    MuJoCo's collision and constraint stages, a quarter of a step's time, for a
    model where nothing can collide (:func:`can_collide`); it changes no number.
    """
    (l1, l2), (m1, m2) = arm.lengths, arm.masses
    r1, r2 = link_radii(arm)
    root = ET.Element("mujoco", model=name)
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
    option = ET.SubElement(root, "option", timestep=_f(timestep), integrator=INTEGRATOR, gravity=_v(0, -arm.gravity, 0))
    if skip_contacts:
        if can_collide(arm, obstacles):
            raise ValueError("skip_contacts: this arm can touch its obstacles")
        ET.SubElement(option, "flag", contact="disable", constraint="disable")
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", pos="0 0 5", dir="0 0 -1", directional="true")
    ET.SubElement(world, "geom", name="base", type="cylinder", size=_v(0.05, 0.03), rgba="0.3 0.3 0.3 1", contype="0", conaffinity="0")
    for i, obstacle in enumerate(obstacles):
        _obstacle_geom(world, i, obstacle)

    link1 = ET.SubElement(world, "body", name="link1")
    _rod_inertial(link1, l1, m1, r1)
    ET.SubElement(link1, "joint", name="shoulder", type="hinge", axis="0 0 1", damping="0", armature="0", frictionloss="0")
    _link_geom(link1, "link1", l1, r1, "0.2 0.4 0.8 1")
    link2 = ET.SubElement(link1, "body", name="link2", pos=_v(l1, 0, 0))
    payload = getattr(arm, "payload", (0.0, 0.0))
    _link2_with_payload(link2, l2, m2, r2, payload)
    ET.SubElement(link2, "joint", name="elbow", type="hinge", axis="0 0 1", damping="0", armature="0", frictionloss="0")
    _link_geom(link2, "link2", l2, r2, "0.9 0.6 0.2 1")
    ET.SubElement(link2, "site", name="tip", pos=_v(l2, 0, 0), size="0.01")
    if payload[0] > 0:  # drawn only: its mass and inertia are in link 2's inertial above
        ET.SubElement(link2, "geom", name="payload", type="sphere", pos=_v(l2, 0, 0), size=_f(2 * VISUAL_RADIUS),
                      rgba="0.5 0.5 0.5 1", contype="0", conaffinity="0")

    actuators = ET.Element("actuator")
    targets = [("joint", "shoulder"), ("joint", "elbow")]
    if arm.actuation == "absolute":
        # Link 2's motor turns link 2 against the base: it acts on
        # q2 = shoulder + elbow, the length of this fixed tendon.
        tendon = ET.SubElement(root, "tendon")
        fixed = ET.SubElement(tendon, "fixed", name="link2_angle")
        ET.SubElement(fixed, "joint", joint="shoulder", coef="1")
        ET.SubElement(fixed, "joint", joint="elbow", coef="1")
        targets = [("joint", "shoulder"), ("tendon", "link2_angle")]
    motor_names = ("link1", "link2") if arm.actuation == "absolute" else ("shoulder", "elbow")
    for i, ((kind, target), motor) in enumerate(zip(targets, motor_names)):
        limits = {} if torque_limits is None else {"ctrlrange": _v(-torque_limits[i], torque_limits[i])}
        ET.SubElement(actuators, "motor", {"name": f"motor_{motor}", kind: target, "gear": "1", **limits})
    root.append(actuators)
    return root


def to_xml(arm, obstacles=(), name: str = "armopt", timestep: float = TIMESTEP, torque_limits=None, skip_contacts: bool = False) -> str:
    """The MJCF text of ``arm`` and ``obstacles`` (see :func:`model_element`)."""
    root = model_element(arm, obstacles, name, timestep, torque_limits, skip_contacts)
    ET.indent(root)
    # (the name stays out of the comment: a "--" in it would end the comment)
    comment = (
        f"<!-- written by armopt; {arm.actuation} actuation; qpos = (q1, q2 - q1) of armopt's absolute "
        "angles (docs/model.md, MuJoCo) -->\n"
    )
    return comment + ET.tostring(root, encoding="unicode") + "\n"


def problem_xml(problem, timestep: float = TIMESTEP) -> str:
    """The MJCF text of a problem's arm, obstacles and motor torque limits."""
    return to_xml(problem.arm, problem.obstacles, problem.name, timestep, problem.limits.torque)


def export(problem, path) -> Path:
    """Write :func:`problem_xml` to ``path`` (atomically); returns the path."""
    from .results import write_text_atomic

    path = Path(path)
    write_text_atomic(path, problem_xml(problem))
    return path

