"""Slave parallel stage: the closed form satisfies the report's equations, the numerical forward kinematics
inverts it, and the chosen geometry keeps strokes and conditioning in bounds over the workspace."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from console.kinematics import _slave_parallel as _sp
from console.kinematics import _slave_stage as _stage
from console.kinematics import slave
from console.kinematics._slave_parallel import platform_pose
from console.kinematics.limits import WorkspaceError

GEOM = slave.default_slave_geometry()
LIM = GEOM.limits
NO_ACT = slave.SlaveActuators(*[0.0] * 6)


def joints_at(tilt_rad, azimuth_rad, depth_m, roll_rad=0.3, t5=0.2, t6=-0.4):
    R = Rotation.from_euler("ZYZ", [azimuth_rad, tilt_rad, roll_rad - azimuth_rad])
    serial = slave.SerialJoints(*R.as_euler("ZYX"), depth_m, t5, t6)
    T = slave.forward_kinematics(slave.SlaveJoints(serial, NO_ACT))
    return slave.inverse_kinematics(T, previous=slave.SlaveJoints(serial, NO_ACT))


def workspace_grid(n_tilt=6, n_az=12, n_depth=6):
    for tilt in np.linspace(0.0, LIM.cone_half_angle_rad * 0.9999, n_tilt):
        for az in np.linspace(-math.pi, math.pi, n_az, endpoint=False):
            for d in np.linspace(LIM.insertion_min_m * 1.0001, LIM.insertion_max_m * 0.9999, n_depth):
                yield tilt, az, d


workspace = st.builds(
    joints_at,
    st.floats(0.0, LIM.cone_half_angle_rad * 0.999),
    st.floats(-math.pi, math.pi),
    st.floats(LIM.insertion_min_m * 1.001, LIM.insertion_max_m * 0.999),
    st.floats(-math.pi, math.pi),
)


@settings(max_examples=100, deadline=None)
@given(workspace)
def test_closed_form_satisfies_3_18_3_20_3_22_and_3_34_to_3_37(joints):
    pj = slave.parallel_joints(joints)
    R, W = platform_pose(pj.t_p1_rad, pj.t_p2_rad, pj.t_p3_m, pj.t_p4_rad, pj.t_p5_rad)
    R, W = np.array(R).reshape(3, 3), np.array(W)
    G = GEOM.T_m_f
    Rb = slave.link_poses(joints)["tool_arm"][:3, :3]
    n_f, d = Rb[:, 2], joints.serial.theta_s4_m
    n_m = G[:3, :3] @ n_f
    p_m = (G @ np.r_[-(GEOM.tool_arm_length_m - d) * n_f, 1.0])[:3]  # (3.16)
    np.testing.assert_allclose(R[:, 2], n_m, atol=1e-14)  # (3.17)-(3.18)
    assert W @ n_m == pytest.approx(p_m @ n_m, abs=1e-14)  # (3.19)-(3.20)
    np.testing.assert_allclose(W + GEOM.p_wy_m * R[:, 1], p_m, atol=1e-14)  # (3.21)-(3.22)
    assert np.linalg.norm(W + R @ GEOM.s1w_m - GEOM.p_o1m_m) == pytest.approx(pj.l1_m, abs=1e-15)  # (3.34)
    assert np.linalg.norm(W + R @ GEOM.s2w_m - GEOM.p_o2m_m) == pytest.approx(pj.l2_m, abs=1e-15)  # (3.35)
    c, s = math.cos(pj.t_p6_rad), math.sin(pj.t_p6_rad)
    R_ball = G[:3, :3].T @ R @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])  # (3.36)-(3.37)
    np.testing.assert_allclose(R_ball, Rb, atol=1e-14)
    np.testing.assert_allclose(joints.actuators[:4], (pj.t_p3_m, pj.l1_m, pj.l2_m, pj.t_p6_rad), atol=1e-14)


@settings(max_examples=60, deadline=None)
@given(workspace)
def test_numerical_parallel_fk_inverts_the_closed_form_ik(joints):
    for seed in (None, joints):
        found = slave.parallel_forward_kinematics(joints.actuators, seed=seed)
        # Angles as angles: a ball angle at the +-pi seam may come back on its other side (the same rotation).
        diff = np.subtract(found.serial, joints.serial)
        angles = [0, 1, 2, 4, 5]  # theta_s4 is the insertion, in m
        diff[angles] = np.remainder(diff[angles] + math.pi, 2 * math.pi) - math.pi
        np.testing.assert_allclose(diff, 0.0, atol=1e-9)
        fk = slave.forward_kinematics
        np.testing.assert_allclose(fk(found), fk(joints), atol=1e-9)
        assert found.actuators == joints.actuators


def test_parallel_fk_seeded_from_a_neighbour_converges():
    a, b = joints_at(0.40, 1.0, 0.12), joints_at(0.38, 1.05, 0.118)
    found = slave.parallel_forward_kinematics(a.actuators, seed=b, gripper_opening_m=0.004)
    np.testing.assert_allclose(found.serial, a.serial, atol=1e-9)
    assert found.gripper_opening_m == 0.004


def test_parallel_fk_rejects_lengths_outside_the_stroke():
    act = joints_at(0.1, 0.0, 0.1).actuators._replace(t_p3_m=0.5)
    with pytest.raises(WorkspaceError) as err:
        slave.parallel_forward_kinematics(act)
    assert err.value.limit == "t_p3_m"


def test_parallel_fk_reports_lengths_that_do_not_assemble_without_nan():
    act = joints_at(0.1, 0.0, 0.1).actuators._replace(l1_m=LIM.lead_screw_max_m, l2_m=LIM.lead_screw_min_m)
    with pytest.raises(WorkspaceError) as err:
        slave.parallel_forward_kinematics(act)
    assert err.value.limit in ("assembly_residual_m", "cone_half_angle_rad", "insertion_m")
    assert math.isfinite(err.value.value)


def test_parallel_fk_rejects_nan_actuators():
    act = joints_at(0.1, 0.0, 0.1).actuators._replace(l2_m=math.nan)
    with pytest.raises(ValueError, match="finite"):
        slave.parallel_forward_kinematics(act)


def _lengths(tilt, az, d):
    return np.array(joints_at(tilt, az, d).actuators[:3])


def test_lead_screws_stay_within_stroke_over_the_workspace():
    lengths = np.array([_lengths(*p) for p in workspace_grid()])
    assert lengths.min() >= LIM.lead_screw_min_m and lengths.max() <= LIM.lead_screw_max_m
    # The documented range of the design (assets/slave_geometry.json): 0.157-0.375 m.
    assert 0.150 < lengths.min() < 0.165 and 0.365 < lengths.max() < 0.380


def test_no_singularity_over_the_workspace():
    # d(t_p3, l1, l2)/d(tilt about x, tilt about y, insertion): smallest singular value bounded away from 0.
    eps = 1e-6
    worst = math.inf
    for tilt, az, d in workspace_grid(5, 8, 5):
        n = Rotation.from_euler("ZYZ", [az, tilt, -az])
        base = _lengths(tilt, az, d)
        cols = []
        for axis in ((1, 0, 0), (0, 1, 0)):
            tilted = (Rotation.from_rotvec(eps * np.array(axis)) * n).as_euler("ZYZ")
            cols.append((_tilted_lengths(tilted, d) - base) / eps)
        cols.append((_lengths(tilt, az, d + eps) - base) / eps)
        worst = min(worst, np.linalg.svd(np.array(cols).T, compute_uv=False)[-1])
    assert worst > 0.03  # m/rad; the design's minimum is ~0.047


def _tilted_lengths(zyz, d):
    R = Rotation.from_euler("ZYZ", zyz)
    serial = slave.SerialJoints(*R.as_euler("ZYX"), d, 0.0, 0.0)
    T = slave.forward_kinematics(slave.SlaveJoints(serial, NO_ACT))
    return np.array(slave.inverse_kinematics(T).actuators[:3])


# Differential tests of the float fast paths against plain numpy references.

#: Two Newton solves that both stop below the residual tolerance (1e-13 m) agree to about the tolerance over
#: the smallest singular value of the Jacobian (~0.05 m/rad, less near the cone's edge): a few 1e-12 rad.
NEWTON_AGREE_RAD = 1e-11


def _random_platform(rng):
    """Platform joints (t1, t2, t4, t5) and a t3 around the workspace."""
    return tuple(rng.uniform(-0.6, 0.6, 4)), float(rng.uniform(0.15, 0.38))


def test_analytic_jacobian_equals_central_differences():
    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(200):
        x, t3 = _random_platform(rng)
        J = np.array(_sp._jacobian(x, t3, GEOM))
        J_num = np.empty((4, 4))
        for j in range(4):
            xp, xm = np.array(x), np.array(x)
            xp[j] += h
            xm[j] -= h
            rp, rm = _sp._residuals(xp, t3, 0.0, 0.0, GEOM), _sp._residuals(xm, t3, 0.0, 0.0, GEOM)
            J_num[:, j] = (np.array(rp) - np.array(rm)) / (2 * h)
        np.testing.assert_allclose(J, J_num, rtol=0, atol=1e-9)


def _solve_platform_fd(t3, l1, l2, seed, geometry):
    """The reference: Newton with a forward-difference Jacobian and numpy's solver."""

    def res(x):
        return np.array(_sp._residuals(x, t3, l1, l2, geometry))

    x = np.array(seed, dtype=float)
    r = res(x)
    for _ in range(_sp.PARALLEL_FK_MAX_ITER):
        if np.max(np.abs(r)) < _sp.PARALLEL_FK_TOL_M:
            break
        J = np.empty((4, 4))
        for j in range(4):
            xp = x.copy()
            xp[j] += 1e-7
            J[:, j] = (res(xp) - r) / 1e-7
        step = np.linalg.solve(J, -r)
        for _ in range(20):
            r_new = res(x + step)
            if np.all(np.isfinite(r_new)) and np.max(np.abs(r_new)) < np.max(np.abs(r)):
                break
            step = step / 2
        x, r = x + step, r_new
    return x


@settings(max_examples=60, deadline=None)
@given(workspace, st.floats(1e-6, 2e-2), st.integers(0, 2**32 - 1))
def test_solve_platform_equals_the_finite_difference_newton(joints, offset, seed):
    pj = slave.parallel_joints(joints)
    start = np.array([pj.t_p1_rad, pj.t_p2_rad, pj.t_p4_rad, pj.t_p5_rad])
    start = start + offset * np.random.default_rng(seed).standard_normal(4)
    fast = _sp.solve_platform(pj.t_p3_m, pj.l1_m, pj.l2_m, tuple(start), GEOM)
    ref = _solve_platform_fd(pj.t_p3_m, pj.l1_m, pj.l2_m, start, GEOM)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=NEWTON_AGREE_RAD)
    np.testing.assert_allclose(fast, (pj.t_p1_rad, pj.t_p2_rad, pj.t_p4_rad, pj.t_p5_rad), atol=1e-11)


def test_float_linear_solve_equals_numpy():
    rng = np.random.default_rng(1)
    for _ in range(500):
        A, y = rng.standard_normal((4, 4)), rng.standard_normal(4)
        np.testing.assert_allclose(_sp._solve4(A.tolist(), y.tolist()), np.linalg.solve(A, y), atol=1e-10)
    assert _sp._solve4([[1.0, 2.0, 0, 0], [2.0, 4.0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], [1.0] * 4) is None


def test_shaft_from_platform_equals_the_matrix_form():
    rng = np.random.default_rng(2)
    G = GEOM.T_m_f
    for _ in range(200):
        x, t3 = _random_platform(rng)
        pj = slave.ParallelJoints(x[0], x[1], t3, x[2], x[3], 0.3, 0.3, float(rng.uniform(-3, 3)))
        n_f, d, Rb = _sp.shaft_from_platform(pj, GEOM)
        R, W = platform_pose(pj.t_p1_rad, pj.t_p2_rad, pj.t_p3_m, pj.t_p4_rad, pj.t_p5_rad)
        R_fm, R_mw = G[:3, :3].T, np.array(R).reshape(3, 3)
        n_ref = R_fm @ R_mw[:, 2]
        p_f = R_fm @ (np.array(W) + GEOM.p_wy_m * R_mw[:, 1] - G[:3, 3])
        c, s = math.cos(pj.t_p6_rad), math.sin(pj.t_p6_rad)
        Rb_ref = R_fm @ R_mw @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        np.testing.assert_allclose(n_f, n_ref, atol=1e-15)
        assert d == pytest.approx(GEOM.tool_arm_length_m + p_f @ n_ref, abs=1e-15)
        np.testing.assert_allclose(np.array(Rb).reshape(3, 3), Rb_ref, atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(workspace, workspace)
def test_parallel_fk_from_stage_joints_equals_the_seeded_form(joints, seed):
    start = slave.parallel_joints(seed)
    try:
        ref = slave.parallel_forward_kinematics(joints.actuators, seed=seed, gripper_opening_m=0.003)
    except WorkspaceError as exc:
        with pytest.raises(WorkspaceError) as err:
            slave.parallel_forward_kinematics_from(joints.actuators, start, gripper_opening_m=0.003)
        assert err.value.limit == exc.limit
        return
    found, stage = slave.parallel_forward_kinematics_from(joints.actuators, start, gripper_opening_m=0.003)
    assert found == ref
    assert stage[2] == joints.actuators.t_p3_m and stage[5:] == tuple(joints.actuators[1:4])
    np.testing.assert_allclose(slave.parallel_joints(found), stage, atol=1e-11)


def _solve4_loops(A, y):
    """Elimination as loops over rows and columns: the form the written-out :func:`_sp._solve4` unrolls."""
    M = [[*A[i], y[i]] for i in range(4)]
    for k in range(4):
        p, best = k, abs(M[k][k])
        for i in range(k + 1, 4):
            if abs(M[i][k]) > best:
                p, best = i, abs(M[i][k])
        if best == 0.0:
            return None
        M[k], M[p] = M[p], M[k]
        for i in range(k + 1, 4):
            g = M[i][k] / M[k][k]
            for j in range(k + 1, 5):
                M[i][j] -= g * M[k][j]
    x3 = M[3][4] / M[3][3]
    x2 = (M[2][4] - M[2][3] * x3) / M[2][2]
    x1 = (M[1][4] - M[1][2] * x2 - M[1][3] * x3) / M[1][1]
    x0 = (M[0][4] - M[0][1] * x1 - M[0][2] * x2 - M[0][3] * x3) / M[0][0]
    return (x0, x1, x2, x3)


def test_written_out_linear_solve_equals_the_loops_to_the_bit():
    rng = np.random.default_rng(3)
    for k in range(2000):
        A = rng.standard_normal((4, 4))
        if k % 4 == 0:  # ties and zeros in a pivot column
            A[rng.integers(4), rng.integers(4)] = 0.0
            A[:, rng.integers(4)] = np.round(A[:, rng.integers(4)])
        if k % 7 == 0:
            A[3] = A[0] * 2.0  # singular
        y = rng.standard_normal(4)
        assert _sp._solve4(A.tolist(), y.tolist()) == _solve4_loops(A.tolist(), y.tolist())


def _stage_start(joints, offset, seed):
    pj = slave.parallel_joints(joints)
    start = np.array([pj.t_p1_rad, pj.t_p2_rad, pj.t_p4_rad, pj.t_p5_rad])
    return pj, tuple(start + offset * np.random.default_rng(seed).standard_normal(4))


@settings(max_examples=150, deadline=None)
@given(workspace, st.one_of(st.just(0.0), st.floats(1e-9, 0.5)), st.integers(0, 2**32 - 1))
def test_fused_stage_solve_equals_solve_platform_and_shaft_from_platform(joints, offset, seed):
    """Seeds from the solution itself to half a radian off (where steps get halved, or the solve fails)."""
    pj, start = _stage_start(joints, offset, seed)
    lengths = (pj.t_p3_m, pj.l1_m, pj.l2_m)
    try:
        x = _sp.solve_platform(*lengths, start, GEOM)
    except WorkspaceError as exc:
        with pytest.raises(WorkspaceError) as err:
            _stage.solve_stage(*lengths, pj.t_p6_rad, start, GEOM)
        assert err.value.limit == exc.limit
        return
    stage = _stage.solve_stage(*lengths, pj.t_p6_rad, start, GEOM)
    ref = slave.ParallelJoints(x[0], x[1], pj.t_p3_m, x[2], x[3], pj.l1_m, pj.l2_m, pj.t_p6_rad)
    np.testing.assert_allclose(stage, ref, rtol=0, atol=NEWTON_AGREE_RAD)
    assert stage[2] == pj.t_p3_m and stage[5:] == pj[5:]
    n_ref, d_ref, Rb_ref = _sp.shaft_from_platform(ref, GEOM)
    n_f, d, Rb = stage.shaft
    np.testing.assert_allclose(n_f, n_ref, rtol=0, atol=NEWTON_AGREE_RAD)
    assert d == pytest.approx(d_ref, abs=NEWTON_AGREE_RAD)
    np.testing.assert_allclose(Rb, Rb_ref, rtol=0, atol=NEWTON_AGREE_RAD)
    # Given the solution, the shaft is shaft_from_platform's arithmetic exactly.
    n_same, d_same, Rb_same = _sp.shaft_from_platform(stage, GEOM)
    assert (tuple(n_same), d_same, Rb_same) == (n_f, d, Rb)


@settings(max_examples=100, deadline=None)
@given(workspace, st.floats(1e-9, 1e-2), st.integers(0, 2**32 - 1))
def test_a_converged_stage_solved_again_from_itself_is_returned_unchanged(joints, offset, seed):
    """What lets SlaveArm skip the solve while the lead screws stand still: exact, not to a tolerance."""
    pj, start = _stage_start(joints, offset, seed)
    lengths = (pj.t_p3_m, pj.l1_m, pj.l2_m)
    stage = _stage.solve_stage(*lengths, pj.t_p6_rad, start, GEOM)
    again = _stage.solve_stage(*lengths, pj.t_p6_rad, (stage[0], stage[1], stage[3], stage[4]), GEOM)
    assert stage.exact and again.exact
    assert tuple(again) == tuple(stage) and again.shaft == stage.shaft
    assert _stage.reuse(stage, *lengths, pj.t_p6_rad, GEOM) is stage
    # Another tool roll turns the same shaft: the solve's answer, without solving.
    t6 = pj.t_p6_rad + offset
    rolled = _stage.solve_stage(*lengths, t6, (stage[0], stage[1], stage[3], stage[4]), GEOM)
    reused = _stage.reuse(stage, *lengths, t6, GEOM)
    assert tuple(reused) == tuple(rolled) and reused.shaft == rolled.shaft and reused.exact
    # Any change of the lead screws or the geometry solves anew, and so does a plain seed.
    for t3, l1, l2 in ((pj.t_p3_m + 1e-12, pj.l1_m, pj.l2_m), (pj.t_p3_m, pj.l1_m, pj.l2_m * (1 + 1e-15))):
        assert _stage.reuse(stage, t3, l1, l2, pj.t_p6_rad, GEOM) is None
    assert _stage.reuse(stage, *lengths, pj.t_p6_rad, slave.SlaveGeometry.design()) is None
    assert _stage.reuse(slave.ParallelJoints(*stage), *lengths, pj.t_p6_rad, GEOM) is None


@settings(max_examples=60, deadline=None)
@given(
    workspace,
    st.floats(-0.5, 0.5),
    st.floats(-1.5, 1.5),
    st.floats(0.0, 0.008),
    st.one_of(st.just(0.0), st.floats(-0.1, 0.1)),
)
def test_parallel_fk_from_a_solved_stage_with_still_screws_equals_a_new_solve(joints, t5, t6, opening, roll):
    """Same lead screws, new wrist, gripper and maybe tool roll: the joint state a solve gives, to the bit."""
    _, stage = slave.parallel_forward_kinematics_from(joints.actuators, slave.parallel_joints(joints))
    act = joints.actuators._replace(t_s5_rad=t5, t_s6_rad=t6, t_p6_rad=joints.actuators.t_p6_rad + roll)
    try:  # solved from the same point
        solved, again = slave.parallel_forward_kinematics_from(
            act, slave.ParallelJoints(*stage), gripper_opening_m=opening
        )
    except WorkspaceError as exc:  # the roll left its range: refused the same way
        with pytest.raises(WorkspaceError) as err:
            slave.parallel_forward_kinematics_from(act, stage, gripper_opening_m=opening)
        assert err.value.limit == exc.limit
        return
    reused, next_seed = slave.parallel_forward_kinematics_from(act, stage, gripper_opening_m=opening)
    assert reused == solved and tuple(next_seed) == tuple(again)
    assert (next_seed is stage) == (act.t_p6_rad == stage.t_p6_rad)


def test_a_solve_ending_on_refused_steps_takes_the_shaft_of_the_accepted_iterate(monkeypatch):
    """With no tolerance to reach, Newton stops when halving no longer reduces the residual: the last pose
    evaluated is a refused one, and the shaft must still be the accepted solution's."""
    for module in (_sp, _stage):
        monkeypatch.setattr(module, "PARALLEL_FK_TOL_M", 0.0)
    rng = np.random.default_rng(4)
    for _ in range(30):
        joints = joints_at(rng.uniform(0, 0.5), rng.uniform(-3, 3), 0.1)
        pj, start = _stage_start(joints, 1e-3, rng.integers(9))
        lengths = (pj.t_p3_m, pj.l1_m, pj.l2_m)
        x = _sp.solve_platform(*lengths, start, GEOM)
        stage = _stage.solve_stage(*lengths, pj.t_p6_rad, start, GEOM)
        assert not stage.exact
        np.testing.assert_allclose((stage[0], stage[1], stage[3], stage[4]), x, rtol=0, atol=NEWTON_AGREE_RAD)
        n_f, d, Rb = _sp.shaft_from_platform(stage, GEOM)
        assert stage.shaft == (tuple(n_f), d, Rb)


@settings(max_examples=100, deadline=None)
@given(workspace, st.floats(1e-8, 1e-4), st.integers(0, 2**32 - 1))
def test_stage_solve_from_a_near_seed_converges_within_the_tolerance(joints, offset, seed):
    """The loop's case: a seed a tick away, where chord steps finish what a Newton step began."""
    pj, start = _stage_start(joints, offset, seed)
    lengths = (pj.t_p3_m, pj.l1_m, pj.l2_m)
    stage = _stage.solve_stage(*lengths, pj.t_p6_rad, start, GEOM)
    assert stage.exact
    x = (stage[0], stage[1], stage[3], stage[4])
    assert _sp._worst(_sp._residuals(x, *lengths, GEOM)) < _sp.PARALLEL_FK_TOL_M
    ref = _sp.solve_platform(*lengths, start, GEOM)
    np.testing.assert_allclose(x, ref, rtol=0, atol=NEWTON_AGREE_RAD)
