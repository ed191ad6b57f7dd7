"""Kinematics against independent references: the report's poses, finite differences, identities."""

import ast
import math
import pathlib
import pickle

import numpy as np
import pytest

from ur3_gym import kinematics as kin

DEG = math.pi / 180.0
# Official UR3 lengths (UR_FACTS.md), written here independently of the package's tables.
A2, A3, D4, D5, D6 = 0.24365, 0.21325, 0.11235, 0.08535, 0.0819


def _rz(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _tz(z):
    T = np.eye(4)
    T[2, 3] = z
    return T


def _random_q(n, seed=0):
    return np.random.default_rng(seed).uniform(-math.pi, math.pi, (n, 6))


def _grid_q():
    # Every combination of multiples of pi/2 on joints 2..5 (q1 and q6 do not change the arm's shape).
    values = np.array([-1, 0, 1, 2]) * (math.pi / 2)
    grid = np.stack(np.meshgrid(values, values, values, values, indexing="ij"), -1).reshape(-1, 4)
    q = np.zeros((len(grid), 6))
    q[:, 1:5] = grid
    q[:, 0] = 0.3
    q[:, 5] = -0.7
    return q


# --------------------------------------------------------------------------------------------------
# The report's validation poses (appendix A), in the Table 1 convention, base frame at the shoulder.
# Hand derivation from Table 1: at q = 0 the upper arm a2, the forearm a3 and the wrist link d5 stand
# vertically; d4 and d6 point along -y. Bench: q3 = +90 deg turns the forearm to -x, q4 = -90 deg turns the
# wrist link back up. Lying: q2 = +90 deg lays upper arm and forearm along -x, q4 = -90 deg turns the
# wrist link up.
# --------------------------------------------------------------------------------------------------
REPORT_POSES = {
    "stretched": ([0, 0, 0, 0, 0, 0], [0.0, -(D4 + D6), A2 + A3 + D5]),
    "bench": ([0, 0, 90, -90, 0, 0], [-A3, -(D4 + D6), A2 + D5]),
    "lying": ([0, 90, 0, -90, 0, 0], [-(A2 + A3), -(D4 + D6), D5]),
}


@pytest.mark.parametrize("name", sorted(REPORT_POSES))
def test_report_validation_poses(name):
    q_deg, expected = REPORT_POSES[name]
    T = kin.fk(np.array(q_deg) * DEG, kin.UR3_REPORT)
    np.testing.assert_allclose(T[:3, 3], expected, atol=1e-12)


def test_report_zero_pose_is_ur_upright_pose():
    q_ur = np.array([0, -90, 0, -90, 0, 0]) * DEG
    np.testing.assert_allclose(kin.ur_to_report(q_ur), np.zeros(6), atol=1e-12)
    # Upright in the official frame: the report's stretched position raised by d1.
    np.testing.assert_allclose(kin.fk(q_ur)[:3, 3], [0.0, -(D4 + D6), 0.1519 + A2 + A3 + D5], atol=1e-12)


def test_official_zero_pose_is_stretched_horizontally():
    # UR's zero pose: arm along -x (a2, a3 < 0), d4 + d6 along -y, the wrist link d5 pointing down.
    np.testing.assert_allclose(kin.fk(np.zeros(6))[:3, 3], [-(A2 + A3), -(D4 + D6), 0.1519 - D5], atol=1e-12)


# --------------------------------------------------------------------------------------------------
# FK -> IK -> FK
# --------------------------------------------------------------------------------------------------


def _pose_errors(T_a, T_b):
    pos = np.linalg.norm(T_a[..., :3, 3] - T_b[..., :3, 3], axis=-1)
    ang = kin.orientation_error_angle(T_a[..., :3, :3], T_b[..., :3, :3])
    return pos, ang


def _generic_mask(q, dh):
    # Away from the singularities where the generating q is not an isolated solution.
    T = kin.fk(q, dh)
    p5 = T[:, :3, 3] - dh.d[5] * T[:, :3, 2]
    r = np.hypot(p5[:, 0], p5[:, 1])
    return (np.abs(np.sin(q[:, 4])) > 1e-3) & (np.abs(np.sin(q[:, 2])) > 1e-3) & (r - abs(dh.d[3]) > 1e-3)


@pytest.mark.parametrize("dh", [kin.UR3, kin.UR5, kin.UR10, kin.UR3E, kin.UR16E, kin.UR3_REPORT], ids=lambda d: d.name)
def test_fk_ik_fk_round_trip(dh):
    q = np.concatenate([_random_q(10_000, seed=1), _grid_q()])
    T = kin.fk(q, dh)
    sol = kin.ik(T, dh)
    assert sol.shape == (len(q), 8, 6)
    exists = ~np.isnan(sol).any(axis=-1)
    generic = _generic_mask(q, dh)
    # A pose made by FK has solutions. Only where the wrist is singular (q6 fixed to q6_des) and the arm
    # stretched at the same time can the fixed q6 put the wrist out of the arm's reach.
    wrist_and_elbow = (np.abs(np.sin(q[:, 4])) < 1e-9) & (np.abs(np.sin(q[:, 2])) < 1e-9)
    assert exists.any(axis=1)[~wrist_and_elbow].all()
    assert np.all(sol[exists] > -math.pi) and np.all(sol[exists] <= math.pi)
    n, b = np.nonzero(exists)
    pos, ang = _pose_errors(kin.fk(sol[n, b], dh), T[n])
    assert pos.max() <= 1e-9
    assert ang.max() <= 1e-9
    # Away from singularities the generating q is one of the solutions (mod 2 pi).
    dist = np.abs(kin.wrap_angle(sol - q[:, None, :])).max(axis=-1)
    dist = np.where(exists, dist, np.inf).min(axis=1)
    assert generic.sum() > 9_000
    assert dist[generic].max() <= 1e-7


def test_generic_pose_has_eight_distinct_solutions():
    q = np.array([0.4, -1.1, 1.3, -0.9, 1.2, 0.5])
    sol = kin.ik(kin.fk(q))
    assert sol.shape == (8, 6)
    # Distinct branches: pairwise joint distance is large.
    d = np.abs(kin.wrap_angle(sol[:, None] - sol[None])).max(axis=-1)
    assert np.all(d[~np.eye(8, dtype=bool)] > 1e-3)


def test_branch_order_is_documented_signs():
    q = np.array([0.4, -1.1, 1.3, -0.9, 1.2, 0.5])
    sol = kin.ik(kin.fk(q))
    assert np.all(sol[[0, 1, 4, 5], 4] >= 0) and np.all(sol[[2, 3, 6, 7], 4] <= 0)  # wrist up / down
    assert np.all(sol[0::2, 2] >= 0) and np.all(sol[1::2, 2] <= 0)  # elbow up / down


def test_single_ik_equals_batched_rows():
    q = _random_q(50, seed=2)
    T = kin.fk(q)
    batched = kin.ik(T)
    for i in range(len(q)):
        single = kin.ik(T[i])
        rows = batched[i][~np.isnan(batched[i]).any(axis=-1)]
        np.testing.assert_allclose(single, rows, atol=1e-12)


def test_wrist_singularity_sets_q6_to_q6_des():
    q = np.array([0.3, -1.0, 1.2, -0.5, 0.0, 0.8])  # sin q5 = 0
    T = kin.fk(q)
    sol = kin.ik(T, q6_des=0.25)
    assert len(sol) == 8
    # The generating shoulder branch is singular; the other shoulder branch is not and keeps its own q6.
    singular = np.abs(np.sin(sol[:, 4])) < 1e-9
    assert singular.sum() == 4
    np.testing.assert_allclose(sol[singular, 5], 0.25, atol=1e-12)
    pos, ang = _pose_errors(kin.fk(sol), np.broadcast_to(T, (len(sol), 4, 4)))
    assert pos.max() <= 1e-9 and ang.max() <= 1e-9


def test_unreachable_pose_gives_empty_and_nan():
    T = np.eye(4)
    T[:3, 3] = [0.9, 0.0, 0.2]  # beyond the UR3's 0.5 m reach
    assert kin.ik(T).shape == (0, 6)
    assert np.isnan(kin.ik(T[None])).all()
    with pytest.raises(kin.UnreachablePoseError, match="no IK solution"):
        kin.ik_closest(T, np.zeros(6))


def test_ik_closest_picks_nearest_branch_and_wrap():
    q = np.array([0.4, -1.1, 1.3, -0.9, 1.2, 0.5])
    q_ref = q + 0.05
    np.testing.assert_allclose(kin.ik_closest(kin.fk(q), q_ref), q, atol=1e-9)
    # A reference one turn away on q1 and q6 selects the wrapped solution inside +-2 pi.
    q_far = q + np.array([-2 * math.pi, 0, 0, 0, 0, -2 * math.pi])
    np.testing.assert_allclose(kin.ik_closest(kin.fk(q), q_far + 0.01), q_far, atol=1e-9)
    # Batched equals single.
    qs = _random_q(20, seed=3)
    batched = kin.ik_closest(kin.fk(qs), qs + 0.01)
    for i in range(20):
        np.testing.assert_allclose(batched[i], kin.ik_closest(kin.fk(qs[i]), qs[i] + 0.01), atol=1e-12)


def test_ik_path_is_ik_closest_instant_after_instant_and_ends_where_the_path_leaves_the_workspace():
    # The reference: ik_closest per instant from the previous joints, one call each, a path ending at its first
    # unreachable instant; ik_path solves all instants at once and must choose the same branches and wraps.
    rng = np.random.default_rng(5)
    start = _random_q(3, seed=4)
    drift = np.cumsum(rng.normal(0.0, 0.02, size=(3, 40, 6)), axis=1)
    T = kin.fk((start[:, None, :] + drift).reshape(-1, 6)).reshape(3, 40, 4, 4)
    T[1, 25:, :3, 3] *= 10.0  # path 1 leaves the workspace at instant 25
    q, valid = kin.ik_path(T, start + 0.01)
    for j in range(3):
        prev = start[j] + 0.01
        for k in range(40):
            try:
                prev = kin.ik_closest(T[j, k], prev)
            except kin.UnreachablePoseError:
                assert j == 1 and k == 25 and not valid[j, k:].any() and valid[j, :k].all()
                np.testing.assert_array_equal(q[j, k:], np.broadcast_to(q[j, k - 1], (40 - k, 6)))
                break
            np.testing.assert_allclose(q[j, k], prev, rtol=0, atol=1e-12)
    assert valid[0].all() and valid[2].all()
    with pytest.raises(ValueError, match=r"expected T \(K, N, 4, 4\) with q_start \(K, 6\)"):
        kin.ik_path(T[0], start[0])


def test_ik_closest_respects_limits():
    q = np.array([0.4, -1.1, 1.3, -0.9, 1.2, 0.5])
    T = kin.fk(q)
    # A q1 window [0.5, 0.3 + 2 pi] excludes every wrap of the generating q1 = 0.4: the other shoulder wins.
    lo, hi = np.full(6, -7.0), np.full(6, 7.0)
    lo[0], hi[0] = 0.5, 0.3 + 2 * math.pi
    out = kin.ik_closest(T, q, q_min=lo, q_max=hi)
    assert 0.5 <= out[0] <= 0.3 + 2 * math.pi
    other_shoulder = kin.ik(T)[:4, 0]
    assert np.isclose(kin.wrap_angle(out[0] - other_shoulder[0]), 0.0, atol=1e-12)
    np.testing.assert_allclose(kin.fk(out), T, atol=1e-9)
    # A window that no branch's q1 can enter: unreachable within the limits.
    lo[0], hi[0] = 0.41, 0.42
    with pytest.raises(kin.UnreachablePoseError, match="within the joint limits"):
        kin.ik_closest(T, q, q_min=lo, q_max=hi)


# --------------------------------------------------------------------------------------------------
# Jacobian
# --------------------------------------------------------------------------------------------------


def _skew_to_vec(S):
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) / 2


@pytest.mark.parametrize("dh", [kin.UR3, kin.UR3_REPORT, kin.UR10E], ids=lambda d: d.name)
def test_jacobian_matches_finite_differences(dh):
    h = 1e-6
    for q in _random_q(20, seed=4):
        J = kin.jacobian(q, dh)
        T = kin.fk(q, dh)
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = h
            Tp, Tm = kin.fk(q + dq, dh), kin.fk(q - dq, dh)
            v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            # omega from dR/dq R^T = skew(omega).
            w = _skew_to_vec((Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T[:3, :3].T)
            np.testing.assert_allclose(J[:3, i], v, atol=1e-8)
            np.testing.assert_allclose(J[3:, i], w, atol=1e-8)


def _rank(J):
    return np.linalg.matrix_rank(J, tol=1e-9)


def test_report_rank_claims():
    rep = kin.UR3_REPORT
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, 6)
        assert _rank(kin.jacobian(q, rep)) == 6  # generic
        q5 = q.copy()
        q5[4] = 0.0
        assert _rank(kin.jacobian(q5, rep)) == 5  # wrist: sin q5 = 0
        q5[4] = math.pi
        assert _rank(kin.jacobian(q5, rep)) == 5
        q3 = q.copy()
        q3[2] = 0.0
        assert _rank(kin.jacobian(q3, rep)) == 5  # elbow stretched: sin q3 = 0
    assert _rank(kin.jacobian(np.zeros(6), rep)) == 3  # the report's initial pose
    q = rng.uniform(-math.pi, math.pi, 6)
    q[1:4] = 0.0
    assert _rank(kin.jacobian(q, rep)) == 4


def test_report_zero_pose_jacobian_matches_appendix_c():
    # Appendix C, figure 19 (rounded to 3 decimals): first row and the angular rows.
    J = kin.jacobian(np.zeros(6), kin.UR3_REPORT)
    np.testing.assert_allclose(J[0], [D4 + D6, -(A2 + A3 + D5), -(A3 + D5), -D5, D6, 0], atol=1e-12)
    np.testing.assert_allclose(J[0], [0.192, -0.54, -0.296, -0.083, 0.082, 0], atol=3e-3)
    np.testing.assert_allclose(J[4], [0, -1, -1, -1, 0, -1], atol=1e-12)
    np.testing.assert_allclose(J[5], [1, 0, 0, 0, 1, 0], atol=1e-12)


def test_report_and_official_conventions_agree():
    q_ur = _random_q(200, seed=6)
    q_rep = kin.ur_to_report(q_ur)
    np.testing.assert_allclose(kin.report_to_ur(q_rep), q_ur, atol=1e-12)
    lhs = kin.fk(q_rep, kin.UR3_REPORT)
    rhs = _tz(0.0 - 0.1519) @ kin.fk(q_ur, kin.UR3) @ _rz(math.pi)
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)
    np.testing.assert_allclose(kin.jacobian(q_rep, kin.UR3_REPORT), kin.jacobian(q_ur, kin.UR3), atol=1e-12)
    # Same manipulability too.
    np.testing.assert_allclose(kin.manipulability(q_rep, kin.UR3_REPORT), kin.manipulability(q_ur), rtol=1e-9)


def test_manipulability_is_sqrt_det_jjt():
    q = _random_q(30, seed=7)
    J = kin.jacobian(q)
    np.testing.assert_allclose(kin.manipulability(q), np.sqrt(np.linalg.det(J @ np.swapaxes(J, 1, 2))), rtol=1e-9)
    assert kin.manipulability(np.array([0, -1, 1, -1, 0.0, 0])) < 1e-12  # wrist singularity


def test_batched_equals_single():
    q = _random_q(25, seed=8)
    F, J, T = kin.frames(q), kin.jacobian(q), kin.fk(q)
    for i in range(len(q)):
        # The single pose goes through math.sin, the batch through numpy's: builds whose SIMD sine differs from the
        # C library's in the last bits (seen: numpy 1.24 with AVX-512, 3 ulp) move the frames by ~1e-16.
        np.testing.assert_allclose(kin.frames(q[i]), F[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(kin.jacobian(q[i]), J[i], atol=1e-12)
        np.testing.assert_allclose(kin.fk(q[i]), T[i], atol=1e-12)
    np.testing.assert_allclose(F[:, 6], T, atol=1e-12)


def test_frames_are_dh_products():
    # Frame i = A_1 ... A_i with A_i built from its definition Rz Tz Tx Rx.
    q = _random_q(1, seed=9)[0]
    dh = kin.UR3
    T = np.eye(4)
    for i in range(6):
        ca, sa = math.cos(dh.alpha[i]), math.sin(dh.alpha[i])
        rx = np.array([[1, 0, 0, 0], [0, ca, -sa, 0], [0, sa, ca, 0], [0, 0, 0, 1.0]])
        tx = np.eye(4)
        tx[0, 3] = dh.a[i]
        T = T @ _rz(q[i] + dh.offset[i]) @ _tz(dh.d[i]) @ tx @ rx
        np.testing.assert_allclose(kin.frames(q, dh)[i + 1], T, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# Rotations
# --------------------------------------------------------------------------------------------------


def _random_rotations(n, seed=10):
    return kin.fk(_random_q(n, seed))[:, :3, :3]


def test_quaternion_round_trip_and_identity():
    R = _random_rotations(500)
    Q = kin.quaternion_from_rotation(R)
    np.testing.assert_allclose(np.linalg.norm(Q, axis=-1), 1.0, atol=1e-12)
    assert np.all(Q[:, 0] >= 0)
    np.testing.assert_allclose(kin.rotation_from_quaternion(Q), R, atol=1e-12)
    np.testing.assert_allclose(kin.quaternion_from_rotation(np.eye(3)), [1, 0, 0, 0])
    # Rotation by pi about x: quaternion (0, 1, 0, 0).
    np.testing.assert_allclose(kin.quaternion_from_rotation(np.diag([1.0, -1, -1])), [0, 1, 0, 0], atol=1e-12)


def test_rpy_zyx_round_trip_and_definition():
    rng = np.random.default_rng(11)
    angles = np.column_stack([rng.uniform(-3, 3, 100), rng.uniform(-1.5, 1.5, 100), rng.uniform(-3, 3, 100)])
    R = kin.rotation_from_rpy_zyx(angles)
    np.testing.assert_allclose(kin.rpy_zyx_from_rotation(R), angles, atol=1e-12)
    phi, theta, psi = angles[0]
    Rz = _rz(phi)[:3, :3]
    Ry = np.array([[math.cos(theta), 0, math.sin(theta)], [0, 1, 0], [-math.sin(theta), 0, math.cos(theta)]])
    Rx = np.array([[1, 0, 0], [0, math.cos(psi), -math.sin(psi)], [0, math.sin(psi), math.cos(psi)]])
    np.testing.assert_allclose(R[0], Rz @ Ry @ Rx, atol=1e-12)


def test_quaternion_error_properties():
    R = _random_rotations(200, seed=12)
    Q = kin.quaternion_from_rotation(R)
    np.testing.assert_allclose(kin.quaternion_error(Q, Q), 0.0, atol=1e-12)
    # A rotation of angle theta about axis u applied to R gives |e_o| = sin(theta / 2) along u.
    u = np.array([1.0, 2.0, -2.0]) / 3.0
    theta = 0.3
    K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    Rot = np.eye(3) + math.sin(theta) * K + (1 - math.cos(theta)) * K @ K
    Qd = kin.quaternion_from_rotation(Rot @ R)
    e = kin.quaternion_error(Qd, Q)
    np.testing.assert_allclose(e, np.broadcast_to(math.sin(theta / 2) * u, e.shape), atol=1e-12)
    np.testing.assert_allclose(kin.orientation_error_angle(Rot @ R, R), theta, atol=1e-12)
    # The sign of a quaternion does not change the error.
    np.testing.assert_allclose(kin.quaternion_error(-Qd, Q), e, atol=1e-12)


def test_quaternion_error_drives_orientation():
    # Integrating omega = K e_o from a wrong orientation converges to the desired one (Chiaverini & Siciliano).
    Rd = _random_rotations(1, seed=13)[0]
    R = _random_rotations(1, seed=14)[0]
    Qd = kin.quaternion_from_rotation(Rd)
    dt = 0.01
    for _ in range(2000):
        w = 5.0 * kin.quaternion_error(Qd, kin.quaternion_from_rotation(R))
        th = np.linalg.norm(w) * dt
        if th > 0:
            u = w / np.linalg.norm(w)
            K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
            R = (np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K) @ R
    assert kin.orientation_error_angle(Rd, R) < 1e-6


def test_wrap_angle_range():
    # Include the floats one ulp either side of +-pi and +-3 pi, where round-off bites.
    ends = [
        v for c in (-3 * math.pi, -math.pi, math.pi, 3 * math.pi) for v in (np.nextafter(c, -9), c, np.nextafter(c, 9))
    ]
    x = np.concatenate([np.linspace(-30, 30, 20001), ends])
    y = kin.wrap_angle(x)
    assert np.all(y > -math.pi) and np.all(y <= math.pi)
    np.testing.assert_allclose(np.cos(y), np.cos(x), atol=1e-12)
    np.testing.assert_allclose(np.sin(y), np.sin(x), atol=1e-12)
    assert kin.wrap_angle(-math.pi) == math.pi


# --------------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------------


def test_bad_input_raises_clear_errors():
    with pytest.raises(ValueError, match=r"shape \(6,\) or \(N, 6\), got shape \(5,\)"):
        kin.fk(np.zeros(5))
    with pytest.raises(ValueError, match="NaN or inf"):
        kin.jacobian([0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match=r"shape \(4, 4\) or \(N, 4, 4\), got shape \(3, 3\)"):
        kin.ik(np.eye(3))
    with pytest.raises(ValueError, match="NaN or inf"):
        kin.ik(np.full((4, 4), np.inf))
    scaled = np.eye(4)
    scaled[:3, :3] *= 2.0
    with pytest.raises(ValueError, match="rigid transform"):
        kin.ik(scaled)
    mirrored = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match=r"det\(R\)"):
        kin.ik(mirrored[None].repeat(3, axis=0))
    with pytest.raises(ValueError, match="q_ref"):
        kin.ik_closest(np.eye(4), np.zeros(4))
    with pytest.raises(ValueError, match="expected 6 values"):
        kin.DHTable(d=[0] * 5, a=[0] * 6, alpha=[0] * 6)
    with pytest.raises(ValueError, match="UR-family"):
        kin.ik(np.eye(4), kin.DHTable(d=[0.1] * 6, a=[0.1] * 6, alpha=[0] * 6))
    with pytest.raises(ValueError, match="unit quaternion"):
        kin.quaternion_error([1, 1, 0, 0], [1, 0, 0, 0])


def test_dh_table_is_immutable_hashable_and_picklable():
    with pytest.raises(AttributeError):
        kin.UR3.d = (0,) * 6  # type: ignore[misc]
    for dh in (kin.UR3, kin.UR3_REPORT):
        kin.ik(kin.fk(np.full(6, 0.3), dh), dh)  # fills the cached IK frame
        assert "ik_frame" in vars(dh)
        copy = pickle.loads(pickle.dumps(dh))
        assert copy == dh and hash(copy) == hash(dh)
        np.testing.assert_array_equal(
            kin.ik(kin.fk(np.full(6, 0.3), copy), copy), kin.ik(kin.fk(np.full(6, 0.3), dh), dh)
        )
    # The cache belongs to the instance: an equal table built afresh solves the same.
    fresh = kin.DHTable(d=kin.UR5.d, a=kin.UR5.a, alpha=kin.UR5.alpha, name="UR5")
    assert fresh == kin.UR5 and hash(fresh) == hash(kin.UR5)
    assert {kin.UR5: 1}[fresh] == 1


# Published official DH tables (UR_FACTS.md: d1, a2, a3, d4, d5, d6), written here independently of the package.
PUBLISHED_DH = {
    "ur3": (0.1519, -0.24365, -0.21325, 0.11235, 0.08535, 0.0819),
    "ur3e": (0.15185, -0.24355, -0.2132, 0.13105, 0.08535, 0.0921),
    "ur5": (0.089159, -0.425, -0.39225, 0.10915, 0.09465, 0.0823),
    "ur5e": (0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996),
    "ur10": (0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922),
    "ur10e": (0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655),
    "ur16e": (0.1807, -0.4784, -0.36, 0.17415, 0.11985, 0.11655),
}


@pytest.mark.parametrize("model", sorted(PUBLISHED_DH))
def test_presets_are_the_published_tables(model):
    d1, a2, a3, d4, d5, d6 = PUBLISHED_DH[model]
    dh = kin.PRESETS[model]
    # Zero pose, derived by hand from the official convention: arm stretched along x (a2, a3 < 0), d4 + d6
    # along -y, the wrist link d5 pointing down; tool z along -y.
    T = kin.fk(np.zeros(6), dh)
    np.testing.assert_allclose(T[:3, 3], [a2 + a3, -(d4 + d6), d1 - d5], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0.0, -1.0, 0.0], atol=1e-12)
    # Upright pose q2 = q4 = -90 deg: the upper arm and forearm stand vertically above the shoulder.
    T = kin.fk(np.array([0, -90, 0, -90, 0, 0]) * DEG, dh)
    np.testing.assert_allclose(T[:3, 3], [0.0, -(d4 + d6), d1 - a2 - a3 + d5], atol=1e-12)


def test_batch_errors_count_and_name_the_first_bad_entries():
    Q = np.tile([1.0, 1.0, 0.0, 0.0], (1024, 1))
    with pytest.raises(ValueError, match=r"1024 of 1024 entries are bad; first: \[0\] .*norm 1.41421") as err:
        kin.quaternion_error(Q, Q)
    assert len(str(err.value)) < 400
    q = np.zeros((1000, 6))
    q[[7, 500], 2] = np.nan
    with pytest.raises(ValueError, match=r"2 of 1000 entries are bad; first: \[7\] \[0, 0, nan") as err:
        kin.fk(q)
    assert len(str(err.value)) < 300
    T = np.tile(np.eye(4), (500, 1, 1))
    T[3:, :3, :3] *= 2.0
    with pytest.raises(ValueError, match=r"rigid transform.*497 of 500 entries are bad; first: \[3\]") as err:
        kin.ik(T)
    assert len(str(err.value)) < 500


# --------------------------------------------------------------------------------------------------
# Rotation vector and axis-angle
# --------------------------------------------------------------------------------------------------


def _rodrigues(w):
    th = np.linalg.norm(w)
    if th == 0:
        return np.eye(3)
    u = w / th
    K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def _rotations_with_edge_cases():
    R = list(_random_rotations(300, seed=15))
    u = np.array([2.0, -1.0, 2.0]) / 3.0
    for th in (0.0, 1e-17, 1e-9, 1e-3, math.pi - 1e-9, math.pi):
        R.append(_rodrigues(th * u))
    return np.array(R)


def test_rotation_vector_is_the_log_map():
    R = _rotations_with_edge_cases()
    w = kin.rotation_vector(R)
    angle = np.linalg.norm(w, axis=-1)
    assert np.all(angle <= math.pi + 1e-15)
    for Ri, wi in zip(R, w, strict=True):
        np.testing.assert_allclose(_rodrigues(wi), Ri, atol=1e-12)  # exp(log R) = R
    np.testing.assert_allclose(angle, kin.orientation_error_angle(R, np.broadcast_to(np.eye(3), R.shape)), atol=1e-12)
    np.testing.assert_array_equal(kin.rotation_vector(np.eye(3)), np.zeros(3))
    # Batched over any leading shape, and one rotation equals its batch row.
    np.testing.assert_array_equal(kin.rotation_vector(R[:6].reshape(2, 3, 3, 3)), w[:6].reshape(2, 3, 3))
    np.testing.assert_allclose(kin.rotation_vector(R[0]), w[0], rtol=1e-12, atol=1e-12)


def test_rotation_vector_is_bit_identical_to_the_replayed_formula():
    # The expression the v0 environments used for the reference twist (stored episodes replay through it).
    R = _rotations_with_edge_cases()
    Q = kin.quaternion_from_rotation(R)
    n = np.linalg.norm(Q[:, 1:], axis=-1)
    angle = 2.0 * np.arctan2(n, Q[:, 0])
    scale = np.where(n > 1e-15, angle / np.where(n > 1e-15, n, 1.0), 2.0)
    np.testing.assert_array_equal(kin.rotation_vector(R), Q[:, 1:] * scale[:, None])


def test_axis_angle():
    R = _rotations_with_edge_cases()
    axis, angle = kin.axis_angle(R)
    assert axis.shape == (len(R), 3) and angle.shape == (len(R),)
    np.testing.assert_allclose(np.linalg.norm(axis, axis=-1), 1.0, atol=1e-12)
    assert np.all((angle >= 0) & (angle <= math.pi))
    np.testing.assert_allclose(axis * angle[:, None], kin.rotation_vector(R), atol=1e-12)
    a, th = kin.axis_angle(np.eye(3))
    np.testing.assert_array_equal(a, [1.0, 0.0, 0.0])
    assert th == 0.0
    for Ri, ai, thi in zip(R, axis, angle, strict=True):
        a, th = kin.axis_angle(Ri)
        # The single-rotation path, bit for bit the references' original helper.
        Q = kin.quaternion_from_rotation(Ri)
        n = np.linalg.norm(Q[1:])
        expected = (np.array([1.0, 0, 0]), 0.0) if n < 1e-15 else (Q[1:] / n, 2.0 * math.atan2(n, Q[0]))
        np.testing.assert_array_equal(a, expected[0])
        assert th == expected[1]
        np.testing.assert_allclose(a, ai, atol=1e-12)
        assert abs(th - thi) < 1e-12


def test_kinematics_imports_numpy_only():
    allowed = {"__future__", "math", "functools", "dataclasses", "types", "numpy", "ur3_gym.kinematics"}
    package = pathlib.Path(kin.__file__).parent
    for path in package.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module]
            else:
                continue
            for name in names:
                assert name in allowed or name.split(".")[0] in {"numpy"} or name.startswith("ur3_gym.kinematics"), (
                    f"{path.name} imports {name}"
                )


def test_every_public_name_is_exported():
    expected = {
        "DHTable", "UR3", "UR3E", "UR5", "UR5E", "UR10", "UR10E", "UR16E", "UR3_REPORT", "PRESETS",
        "REPORT_JOINT_OFFSET", "UnreachablePoseError", "fk", "fk_and_jacobian", "frames", "jacobian", "ik",
        "ik_closest", "ik_path", "report_to_ur", "ur_to_report", "manipulability", "rpy_zyx_from_rotation",
        "rotation_from_rpy_zyx", "quaternion_from_rotation", "rotation_from_quaternion", "quaternion_error",
        "fk_with_quaternion", "orientation_error_angle", "wrap_angle", "check_joints", "check_transform",
        "rotation_vector", "axis_angle", "fk_tables", "rotation_from_rotation_vector",
    }  # fmt: skip
    assert set(kin.__all__) == expected
    assert all(hasattr(kin, name) for name in expected)


def test_the_twist_cache_stays_bounded_under_calibration_draws_and_exact_for_the_nominal_twists():
    from ur3_gym.kinematics import forward

    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, 6)
    for _ in range(2 * forward._TwistCosSin.LIMIT):  # a new perturbed table each time, as every realistic reset draws
        alpha = np.asarray(kin.UR3.alpha) + rng.normal(0.0, 1e-3, 6)
        table = kin.DHTable(d=kin.UR3.d, a=kin.UR3.a, alpha=alpha.tolist())
        np.testing.assert_allclose(kin.fk(q, table), kin.fk_tables(q[None], np.asarray(table.d)[None],
                                                                   np.asarray(table.a)[None], alpha[None],
                                                                   np.asarray(table.offset)[None])[0],
                                   rtol=1e-12, atol=1e-12)  # fmt: skip
    assert len(forward._TWIST_COS_SIN) <= forward._TwistCosSin.LIMIT
    # The nominal twists (multiples of pi/2) keep their exact cosines and sines, cached or not.
    assert forward._TWIST_COS_SIN[math.pi / 2] == (0.0, 1.0) and forward._TWIST_COS_SIN[-math.pi / 2] == (0.0, -1.0)
