"""MuJoCo as a second simulator: the MJCF model against armopt's own dynamics,
open-loop replays and closed loops in both engines, the export and the engine key."""

import json
import subprocess
import sys
import time
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest

import armopt
from armopt import controllers as ctl
from armopt import mjcf
from armopt.integrate import integrate_torques
from armopt.simulate import controller_function
from armopt.tracking import reference, track

from conftest import ROOT, make_problem

mujoco = pytest.importorskip("mujoco", reason="the mujoco extra (make test installs it)")
from armopt import mujoco_engine  # noqa: E402

ACTUATIONS = ("absolute", "relative")
SPRING = ctl.VirtualSpring(stiffness=(400.0, 400.0), damping=(40.0, 40.0), feedforward=True, gravity_compensation=True)


def _model(arm, obstacles=()):
    model = mujoco.MjModel.from_xml_string(mjcf.to_xml(arm, obstacles))
    return model, mujoco.MjData(model)


def _full_mass_matrix(model, data) -> np.ndarray:
    dense = np.zeros((model.nv, model.nv))
    try:  # mujoco >= 3.3: (m, d, dst)
        mujoco.mj_fullM(model, data, dense)
    except TypeError:  # older: (m, dst, qM)
        mujoco.mj_fullM(model, dense, data.qM)
    return dense


@pytest.mark.parametrize("actuation", ACTUATIONS)
def test_mass_matrix_bias_gravity_and_motors_agree_with_armopt_at_random_states(actuation):
    rng = np.random.default_rng(16)
    T_inv = mjcf.T_INV
    for i in range(20):
        # every other arm carries a payload, folded into link 2's inertial in the MJCF
        payload = (float(rng.uniform(0.1, 3.0)), float(rng.uniform(0.0, 0.2))) if i % 2 else (0.0, 0.0)
        arm = armopt.Arm(
            lengths=tuple(rng.uniform(0.3, 2.0, 2)), masses=tuple(rng.uniform(0.2, 5.0, 2)),
            gravity=float(rng.uniform(0.0, 12.0)), actuation=actuation, payload=payload,
        )
        model, data = _model(arm)
        q, qd, tau = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-6.0, 6.0, 2), rng.uniform(-30.0, 30.0, 2)
        data.qpos[:], data.qvel[:] = mjcf.to_mujoco(q, qd)
        data.ctrl[:] = tau
        mujoco.mj_forward(model, data)
        # K = 1/2 qd^T M qd = 1/2 v^T (T^-T M T^-1) v with v = T qd; forces map by T^-T.
        np.testing.assert_allclose(_full_mass_matrix(model, data), T_inv.T @ arm.mass_matrix(q) @ T_inv, rtol=0, atol=1e-10)
        gravity = T_inv.T @ arm.gravity_vector(q)
        np.testing.assert_allclose(data.qfrc_bias, T_inv.T @ arm.bias(q, qd) + gravity, rtol=0, atol=1e-10)
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(data.qfrc_bias, gravity, rtol=0, atol=1e-10)
        # The motors make the arm's motor torques: f = T^-T S tau.
        np.testing.assert_allclose(data.qfrc_actuator, T_inv.T @ arm.generalized_from_motor_torques(tau), rtol=0, atol=1e-10)
        np.testing.assert_allclose(data.site_xpos[0, :2], arm.fk(q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(T_inv @ data.qacc, arm.forward_dynamics(q, np.zeros(2), tau), rtol=0, atol=1e-9)


def test_the_coordinate_map_is_relative_angles_and_keeps_power():
    q, qd, u = np.array([0.3, 1.1]), np.array([-0.7, 2.0]), np.array([4.0, -1.5])
    qpos, qvel = mjcf.to_mujoco(q, qd)
    np.testing.assert_allclose(qpos, [q[0], q[1] - q[0]])
    back_q, back_qd = mjcf.from_mujoco(qpos, qvel)
    np.testing.assert_allclose(back_q, q)
    np.testing.assert_allclose(back_qd, qd)
    assert float(mjcf.generalized_to_mujoco(u) @ qvel) == pytest.approx(float(u @ qd), rel=1e-14)


def test_absolute_motors_drive_link2_through_both_joints_relative_ones_through_one():
    absolute, _ = _model(armopt.Arm(actuation="absolute"))
    relative, _ = _model(armopt.Arm(actuation="relative"))
    assert absolute.ntendon == 1 and relative.ntendon == 0
    assert list(absolute.actuator_trntype) == [mujoco.mjtTrn.mjTRN_JOINT, mujoco.mjtTrn.mjTRN_TENDON]
    assert list(relative.actuator_trntype) == [mujoco.mjtTrn.mjTRN_JOINT, mujoco.mjtTrn.mjTRN_JOINT]
    for model in (absolute, relative):
        assert np.all(model.dof_damping == 0) and np.all(model.dof_armature == 0) and np.all(model.dof_frictionloss == 0)
        assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4


@pytest.fixture(scope="module", params=ACTUATIONS)
def plan(request):
    problem = make_problem(arm={"actuation": request.param})
    result = armopt.solve(problem)
    assert result.success
    return result


def _replay_each_interval(plan, steps_per_interval):
    """Max over intervals of |MuJoCo - builtin| and |builtin - next node| at the
    end of each interval, each started on its node, under the plan's torques."""
    arm = plan.problem.arm
    h = plan.t[1] - plan.t[0]
    plant = mujoco_engine.Plant(arm, timestep=h / steps_per_interval)
    engines, builtin_to_node = [], []
    for k in range(len(plan.t) - 1):
        x0 = np.concatenate([plan.q[k], plan.qd[k]])
        node = np.concatenate([plan.q[k + 1], plan.qd[k + 1]])
        times = np.linspace(plan.t[k], plan.t[k + 1], steps_per_interval + 1)
        builtin = integrate_torques(arm, x0, times, plan.trajectory.torque)[-1]
        plant.set_state(x0)
        for tau in plan.trajectory.torque((times[:-1] + times[1:]) / 2):  # held over each MuJoCo step
            plant.step(tau)
        engines.append(np.abs(plant.state() - builtin).max())
        builtin_to_node.append(np.abs(builtin - node).max())
    return max(engines), max(builtin_to_node)


def test_open_loop_replay_of_each_interval_lands_on_the_next_node_as_the_builtin_one(plan):
    # 160 steps per 20 ms interval: MuJoCo's own step is 0.25 ms, this half of it.
    difference, to_node = _replay_each_interval(plan, 160)
    assert to_node < 1e-5  # the plan's own accuracy between nodes
    assert difference < 0.1 * to_node
    # What remains is the torque held over each MuJoCo step, sampled at its
    # middle: a second-order error, so 4x the steps gives 16x less.
    coarse, _ = _replay_each_interval(plan, 20)
    fine, _ = _replay_each_interval(plan, 80)
    assert coarse / fine > 12


def test_closed_loop_rms_error_agrees_between_engines(plan):
    builtin, in_mujoco = track(plan, [SPRING], engine="both")
    assert (builtin.engine, in_mujoco.engine) == ("builtin", "mujoco")
    assert in_mujoco.label.endswith("[mujoco]")
    assert in_mujoco.rms_error_m == pytest.approx(builtin.rms_error_m, rel=0.1)
    assert in_mujoco.rms_error_m < 1e-3


def test_mismatch_disturbance_and_noise_act_alike_in_both_engines(plan):
    heavier = plan.problem.arm.replace(masses=(1.0, 1.3))
    pulse = SimpleNamespace(force=(5.0, 0.0), start=0.4, duration=0.05)
    kwargs = dict(plant=heavier, disturbance=pulse, noise=1e-4, seed=3)
    builtin, in_mujoco = track(plan, [SPRING], engine="both", **kwargs)
    exact = track(plan, [SPRING], engine="mujoco")[0]
    assert in_mujoco.rms_error_m > 5 * exact.rms_error_m  # the perturbations do act in MuJoCo
    assert in_mujoco.rms_error_m == pytest.approx(builtin.rms_error_m, rel=0.1)
    assert in_mujoco.max_error_m == pytest.approx(builtin.max_error_m, rel=0.1)


def test_an_unplanned_payload_acts_alike_in_both_engines(plan):
    # MuJoCo carries the load in link 2's inertial (mjcf folds it in), armopt in its energies.
    loaded = plan.problem.arm.replace(payload=(0.5, 0.01))
    builtin, in_mujoco = track(plan, [SPRING], engine="both", plant=loaded)
    exact = track(plan, [SPRING], engine="mujoco")[0]
    assert in_mujoco.rms_error_m > 20 * exact.rms_error_m
    assert in_mujoco.rms_error_m == pytest.approx(builtin.rms_error_m, rel=1e-6)
    np.testing.assert_allclose(in_mujoco.run.x, builtin.run.x, rtol=0, atol=1e-7)


def test_basic_reach_in_mujoco_tracks_below_a_millimetre_faster_than_real_time():
    reach = armopt.solve(armopt.load_problem(ROOT / "problems" / "reach.yaml"))
    track(reach, [SPRING], engine="mujoco", settle=0.0)  # builds the controller and the model once
    start = time.perf_counter()
    result = track(reach, [SPRING], engine="mujoco", settle=0.0, rate_hz=1000)[0]
    wall = time.perf_counter() - start
    assert reach.duration == 1.0 and len(result.run.tau) == 1000
    assert result.rms_error_m < 1e-3
    assert wall < 0.5, f"one simulated second took {wall:.3f} s"


def test_halving_mujocos_step_hardly_changes_the_closed_loop():
    reach = armopt.solve(make_problem())
    arm = reach.problem.arm
    dt = 1e-3
    times = np.arange(int(1.5 / dt)) * dt
    ref = reference(reach, times)
    function = controller_function(SPRING, arm.actuation)
    zeros = np.zeros((len(times), 4))

    def error(timestep):
        states, _, _ = mujoco_engine.simulate(
            function, arm.parameters, arm, reach.problem.start.state, ref, dt, np.full(2, np.inf), zeros[:, :2], zeros,
            timestep=timestep,
        )
        return np.hypot(*(arm.fk_many(states[1:, :2]) - reference(reach, times + dt)[:, 8:10]).T)

    default, halved = error(mjcf.TIMESTEP), error(mjcf.TIMESTEP / 2)
    assert mujoco_engine.substeps_for(dt) == 4
    assert np.abs(default - halved).max() < 1e-9  # against a 0.1 mm tracking error


def test_the_buffered_controller_gives_the_torques_of_a_plain_call():
    function = controller_function(SPRING, "relative")
    arm = armopt.Arm(actuation="relative")
    rng = np.random.default_rng(5)
    buffered = mujoco_engine._Controller(function, arm.parameters, np.array([30.0, 8.0]))

    class Unbuffered:  # a CasADi Function without .buffer (older CasADi) takes the plain path
        size1_in = function.size1_in

        def __call__(self, *args):
            return function(*args)

    plain = mujoco_engine._Controller(Unbuffered(), arm.parameters, np.array([30.0, 8.0]))
    assert buffered._trigger is not None and plain._trigger is None
    for _ in range(5):
        x, ref, noise = rng.normal(size=4), rng.normal(size=12), rng.normal(scale=1e-3, size=4)
        expected = np.asarray(function(x, ref, noise, arm.parameters, [30.0, 8.0])).ravel()
        np.testing.assert_array_equal(buffered(x, ref, noise), expected)
        np.testing.assert_array_equal(plain(x, ref, noise), expected)


@pytest.mark.parametrize("actuation", ACTUATIONS)
def test_without_torque_mujocos_plant_conserves_energy(actuation):
    arm = armopt.Arm(actuation=actuation)
    plant = mujoco_engine.Plant(arm)
    x0 = np.array([0.3, 2.0, 1.5, -2.0])
    plant.set_state(x0)
    energy, kinetic = [arm.energy(x0[:2], x0[2:])], arm.energies(x0[:2], x0[2:])[0]
    for _ in range(200):  # 2 s in ticks of 10 ms
        plant.step(np.zeros(2), 40)
        x = plant.state()
        energy.append(arm.energy(x[:2], x[2:]))
    assert np.abs(np.array(energy) - energy[0]).max() / kinetic < 1e-9


# ---------------------------------------------------------------------- the model file
@dataclass(frozen=True)
class ThickArm:
    """An arm with link_radius (issue 12) before it reaches armopt.Arm."""

    lengths: tuple = (1.0, 0.8)
    masses: tuple = (1.0, 0.5)
    gravity: float = 9.81
    actuation: str = "relative"
    link_radius: tuple = (0.05, 0.03)


def test_capsules_take_link_radius_and_collide_while_thin_rods_only_show():
    obstacle = SimpleNamespace(center=(1.0, -0.5), radius=0.2)
    thick, _ = _model(ThickArm(), [obstacle])
    thin, _ = _model(armopt.Arm(lengths=(1.0, 0.8), masses=(1.0, 0.5), actuation="relative"), [obstacle])
    link1 = mujoco.mj_name2id(thick, mujoco.mjtObj.mjOBJ_GEOM, "link1")
    link2 = mujoco.mj_name2id(thick, mujoco.mjtObj.mjOBJ_GEOM, "link2")
    assert thick.geom_size[link1, 0] == 0.05 and thick.geom_size[link2, 0] == 0.03
    assert thick.geom_contype[link1] == 1 and thin.geom_contype[link1] == 0 and thin.geom_conaffinity[link1] == 0
    # the radius is drawn, not weighed: the inertia is the thin rod's either way
    np.testing.assert_array_equal(thick.body_mass, thin.body_mass)
    np.testing.assert_allclose(thick.body_inertia[1:, 2], [1.0 / 12, 0.5 * 0.64 / 12], rtol=1e-15)
    np.testing.assert_array_equal(thick.body_inertia[:, 2], thin.body_inertia[:, 2])


def test_skipping_contacts_where_nothing_can_collide_changes_no_number():
    obstacle = SimpleNamespace(center=(1.0, -0.5), radius=0.2)
    arm = armopt.Arm()
    finals = []
    for skip in (False, True):
        model = mujoco.MjModel.from_xml_string(mjcf.to_xml(arm, [obstacle], skip_contacts=skip))
        data = mujoco.MjData(model)
        data.qpos[:], data.ctrl[:] = (0.3, 1.0), (2.0, -1.0)
        mujoco.mj_step(model, data, nstep=2000)
        finals.append(np.concatenate([data.qpos, data.qvel]))
    np.testing.assert_array_equal(finals[0], finals[1])
    assert not mjcf.can_collide(arm, [obstacle]) and mjcf.can_collide(ThickArm(), [obstacle])
    with pytest.raises(ValueError, match="can touch"):
        mjcf.to_xml(ThickArm(), [obstacle], skip_contacts=True)


def test_a_thick_arm_falling_onto_an_obstacle_rests_on_it_in_mujoco():
    below = SimpleNamespace(center=(0.5, -0.4), radius=0.2)  # under link 1, held out level

    def fall(obstacles):
        plant = mujoco_engine.Plant(ThickArm(actuation="absolute"), obstacles)
        plant.set_state(np.zeros(4))
        touched = False
        for _ in range(4000):  # 1 s
            plant.step(np.zeros(2))
            touched = touched or plant.in_contact()
        return plant.state(), touched

    (q1, _, qd1, _), touched = fall([below])
    assert touched
    # resting on the cylinder: link 1's lower edge at r = 0.05 below it meets the top at y = -0.2
    assert -0.35 < q1 < -0.2 and abs(qd1) < 0.01
    (q1_free, _, qd1_free, _), touched_free = fall([])
    assert not touched_free and abs(qd1_free) > 1.0


def test_tracking_warns_when_the_arm_touches_an_obstacle_only_mujoco_can_see():
    # The planner keeps the tip clear of the obstacle (collision: end-effector); link 1 sweeps through it.
    problem = make_problem(obstacles=[{"center": [0.5, 0.0], "radius": 0.1}], collision="end-effector", transcription={"intervals": 20})
    plan = armopt.solve(problem, starts=1)
    assert plan.success
    thin = track(plan, [SPRING], engine="mujoco")[0]
    assert thin.run.contact_ticks == 0 and not thin.warnings and thin.rms_error_m < 1e-3
    thick = ThickArm(lengths=(1.0, 1.0), masses=(1.0, 1.0), actuation="absolute", link_radius=(0.05, 0.05))
    stopped = track(plan, [SPRING], engine="mujoco", plant=thick)[0]
    assert stopped.run.contact_ticks > 0
    assert any("touched an obstacle in MuJoCo" in w for w in stopped.warnings)
    assert stopped.rms_error_m > 0.1


def test_obstacle_shapes_become_geoms_in_their_place():
    circle = SimpleNamespace(center=(0.9, 0.9), radius=0.35)
    box = SimpleNamespace(shape="box", center=(1.25, 0.2), size=(0.5, 0.2), angle=0.3)
    wall = SimpleNamespace(shape="wall", point=(0.0, -0.7), normal=(0.0, 1.0))
    model, data = _model(armopt.Arm(), [circle, box, wall])
    mujoco.mj_forward(model, data)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle{i}") for i in range(3)]
    assert [model.geom_type[i] for i in ids] == [mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_PLANE]
    np.testing.assert_allclose(data.geom_xpos[ids[0]], [0.9, 0.9, 0.0])
    assert model.geom_size[ids[0], 0] == 0.35
    np.testing.assert_allclose(model.geom_size[ids[1], :2], [0.25, 0.1])
    np.testing.assert_allclose(data.geom_xmat[ids[1]].reshape(3, 3)[:2, 0], [np.cos(0.3), np.sin(0.3)], atol=1e-12)
    np.testing.assert_allclose(data.geom_xmat[ids[2]].reshape(3, 3)[:, 2], [0.0, 1.0, 0.0], atol=1e-12)  # the free side
    np.testing.assert_allclose(data.geom_xpos[ids[2]], [0.0, -0.7, 0.0])


BLOCK_MUJOCO = "import sys; sys.modules['mujoco'] = None; from armopt.cli import main; sys.exit(main(sys.argv[1:]))"


def _armopt(*args, block_mujoco=False):
    """Run the CLI; ``block_mujoco`` makes ``import mujoco`` fail, as without the extra."""
    prefix = ["-c", BLOCK_MUJOCO] if block_mujoco else ["-m", "armopt"]
    return subprocess.run([sys.executable, *prefix, *map(str, args)], capture_output=True, text=True, timeout=600)


def test_cli_export_writes_a_model_mujoco_loads(tmp_path):
    source = tmp_path / "limited.yaml"
    source.write_text((ROOT / "problems" / "obstacle.yaml").read_text() + "limits: {torque: [30, 12]}\n")
    problem = armopt.load_problem(source)
    target = tmp_path / "models" / "arm.xml"
    result = _armopt("export", source, "--mjcf", target)
    assert result.returncode == 0, result.stderr
    model = mujoco.MjModel.from_xml_path(str(target))
    assert (model.nq, model.nu, model.opt.gravity[1]) == (2, 2, -9.81)
    names = [model.geom(i).name for i in range(model.ngeom)]
    assert sum(name.startswith("obstacle") for name in names) == len(problem.obstacles) == 1
    np.testing.assert_allclose(model.actuator_ctrlrange, [[-30, 30], [-12, 12]])
    assert all(model.actuator_ctrllimited)


def test_cli_export_of_a_bad_file_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("arm: {lengths: [1, 1], masses: [1, 1]}\nstart: {xy: [3, 0]}\ngoal: {xy: [0, 1]}\nduration: 1\n")
    result = _armopt("export", bad, "--mjcf", tmp_path / "x.xml")
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "start.xy" in result.stderr and str(bad) in result.stderr
    assert not (tmp_path / "x.xml").exists()


def test_an_unknown_engine_names_the_key():
    with pytest.raises(armopt.ProblemError, match=r"tracking\.engine: expected one of builtin, mujoco, got 'bullet'"):
        make_problem(tracking={"engine": "bullet"})
    assert make_problem(tracking={"engine": "mujoco"}).tracking.engine == "mujoco"


def test_without_mujoco_the_engine_is_one_input_error(tmp_path):
    text = (ROOT / "problems" / "reach.yaml").read_text().replace("  rate_hz: 1000\n", "  rate_hz: 1000\n  engine: mujoco\n")
    assert "engine: mujoco" in text
    source = tmp_path / "reach_mujoco.yaml"
    source.write_text(text)
    result = _armopt("track", source, "--out", tmp_path, "--no-figures", block_mujoco=True)
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip() == f"armopt: error: {source}: tracking.engine: mujoco is not installed: pip install 'armopt[mujoco]'"
    result = _armopt("track", ROOT / "problems" / "reach.yaml", "--engine", "mujoco", "--out", tmp_path, block_mujoco=True)
    assert result.returncode == 2
    assert result.stderr.strip() == "armopt: error: --engine mujoco: mujoco is not installed: pip install 'armopt[mujoco]'"
    assert not (tmp_path / "reach").exists()


def test_cli_track_with_both_engines_writes_them_side_by_side(tmp_path):
    result = _armopt("track", ROOT / "problems" / "reach.yaml", "--engine", "both", "--out", tmp_path, "--no-figures")
    # reach.yaml's spring without feedforward (~25 mm, for contrast) misses tracking.max_rms_m in both engines.
    assert result.returncode == 1, result.stderr
    entries = json.loads((tmp_path / "reach" / "tracking.json").read_text())
    assert [e["engine"] for e in entries] == ["builtin", "mujoco"] * 4
    assert [e["status"] for e in entries] == ["ok", "ok", "failed", "failed"] + ["ok"] * 4
    for builtin, in_mujoco in zip(entries[::2], entries[1::2]):
        assert in_mujoco["kind"] == builtin["kind"]
        assert in_mujoco["rms_error_m"] == pytest.approx(builtin["rms_error_m"], rel=0.1)
    assert "[mujoco]" in result.stdout
