"""References: derivatives against finite differences, timing laws, workspace checks, benchmark claims."""

import math

import numpy as np
import pytest

from ur3_gym import kinematics as kin
from ur3_gym.robots import UR3_SPEC
from ur3_gym.tasks import TASKS
from ur3_gym.tasks import references as traj
from ur3_gym.tasks.figure_eight import FigureEightReference


def _skew_to_vec(S):
    return np.array([S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0], S[..., 1, 0] - S[..., 0, 1]]).T / 2


def _rx(deg):
    a = math.radians(deg)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


REFERENCES = {
    **{f"benchmark_{name}": (lambda task=task: task.fixed_reference(UR3_SPEC, task.default_duration, "quintic"))
       for name, task in TASKS.items()},
    "tangent_figure_eight": lambda: FigureEightReference(
        duration=5.0,
        center=np.array([-0.3, -0.1, 0.25]),
        half_length=0.08,
        axis=np.array([1.0, 0.5, 0.2]),
        normal=np.array([0.1, 0.0, 1.0]),
        orientation_mode="tangent",
    ),
    "slerp_line": lambda: traj.LineReference(
        duration=3.0,
        start=np.array([-0.3, -0.1, 0.2]),
        end=np.array([-0.25, 0.05, 0.3]),
        orientation=traj.TOOL_DOWN,
        end_orientation=_rx(20) @ traj.TOOL_DOWN,
        timing="trapezoidal",
    ),
    "tangent_circle": lambda: traj.CircleReference(
        duration=5.0,
        center=np.array([-0.3, 0.0, 0.25]),
        radius=0.06,
        normal=np.array([0.2, 0.1, 1.0]),
        orientation_mode="tangent",
        turns=-1.5,
    ),
}


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_velocities_are_time_derivatives(name):
    ref = REFERENCES[name]()
    h = 1e-6
    t = np.linspace(0.05, ref.duration - 0.05, 40)
    p, R, v, w = ref.sample(t)
    pp, Rp, _, _ = ref.sample(t + h)
    pm, Rm, _, _ = ref.sample(t - h)
    np.testing.assert_allclose(v, (pp - pm) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(w, _skew_to_vec((Rp - Rm) / (2 * h) @ np.swapaxes(R, 1, 2)), atol=1e-7)
    # Rotations stay rotations.
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_reference_starts_and_ends_at_rest(name):
    ref = REFERENCES[name]()
    _, _, v, w = ref.sample(np.array([0.0, ref.duration]))
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    np.testing.assert_allclose(w, 0.0, atol=1e-12)


def test_line_geometry():
    ref = REFERENCES["slerp_line"]()
    p, R, _, _ = ref.sample(np.array([0.0, ref.duration / 2, ref.duration]))
    np.testing.assert_allclose(p[0], [-0.3, -0.1, 0.2])
    np.testing.assert_allclose(p[2], [-0.25, 0.05, 0.3], atol=1e-12)
    np.testing.assert_allclose(p[1], [-0.275, -0.025, 0.25], atol=1e-12)  # symmetric timing: midpoint
    np.testing.assert_allclose(R[2], _rx(20) @ traj.TOOL_DOWN, atol=1e-12)
    np.testing.assert_allclose(kin.orientation_error_angle(R[1], R[0]), math.radians(10), atol=1e-12)


def test_circle_geometry():
    ref = REFERENCES["tangent_circle"]()
    t = np.linspace(0, ref.duration, 101)
    p, R, _, _ = ref.sample(t)
    n = ref.normal
    np.testing.assert_allclose(np.linalg.norm(p - ref.center, axis=1), 0.06, atol=1e-12)
    np.testing.assert_allclose((p - ref.center) @ n, 0.0, atol=1e-12)
    # 1.5 turns clockwise: ends opposite the start, orientation turned by -3 pi about n (= pi).
    np.testing.assert_allclose(p[-1] - ref.center, -(p[0] - ref.center), atol=1e-12)
    np.testing.assert_allclose(kin.orientation_error_angle(R[-1], R[0]), math.pi, atol=1e-9)


@pytest.mark.parametrize("law", sorted(traj.TIMING_LAWS))
def test_timing_laws(law):
    tau = np.linspace(0, 1, 10001)
    s, ds = traj.TIMING_LAWS[law](tau)
    assert s[0] == 0 and abs(s[-1] - 1) < 1e-12
    assert np.all(np.diff(s) >= -1e-15)
    np.testing.assert_allclose(np.gradient(s, tau)[1:-1], ds[1:-1], atol=2e-3)


def test_leaving_the_workspace_raises_with_where_and_why():
    with pytest.raises(ValueError, match=r"leaves the workspace at instant \d+ \(t = .* beyond the arm's reach"):
        traj.LineReference(duration=2.0, start=np.array([-0.3, 0, 0.2]), end=np.array([-0.9, 0, 0.2]))
    with pytest.raises(ValueError, match="below the floor"):
        traj.LineReference(duration=2.0, start=np.array([-0.3, 0, 0.2]), end=np.array([-0.3, 0, -0.1]))
    with pytest.raises(ValueError, match="inside the shoulder offset"):
        traj.CircleReference(duration=2.0, center=np.array([0.0, 0.0, 0.3]), radius=0.02)
    with pytest.raises(ValueError, match="timing"):
        TASKS["line"].fixed_reference(UR3_SPEC, 16.0, "cubic")
    with pytest.raises(ValueError, match="radius"):
        traj.CircleReference(center=np.array([-0.3, 0, 0.2]), radius=-1.0)
    with pytest.raises(ValueError, match="start"):
        traj.LineReference(start=np.array([np.nan, 0, 0]), end=np.zeros(3))


def test_random_references_are_reachable_and_seeded():
    for task in TASKS.values():
        a = task.random_reference(np.random.default_rng(3), UR3_SPEC, 4.0, "quintic")
        b = task.random_reference(np.random.default_rng(3), UR3_SPEC, 4.0, "quintic")
        np.testing.assert_array_equal(a.poses(np.linspace(0, 4, 9)), b.poses(np.linspace(0, 4, 9)))
        for seed in range(5):
            ref = task.random_reference(np.random.default_rng(seed), UR3_SPEC, 4.0, "quintic")
            T = ref.poses(np.linspace(0, ref.duration, 50))
            assert not np.isnan(kin.ik(T)).all(axis=-1).all(axis=-1).any()


# ------------------------------------------------------------------------------- batched checks and sampling


def _candidates(n_per_task=60, seed=0, duration=6.0):
    """Unchecked random candidates of every task, reachable and not, tangent figure-eights among them."""
    rng = np.random.default_rng(seed)
    out = []
    with traj.deferred_workspace_checks():
        for task in TASKS.values():
            for _ in range(n_per_task):
                try:
                    out.append(task.random_candidate(rng, UR3_SPEC, duration, "quintic"))
                except ValueError:
                    continue
    return out


def test_deferred_references_skip_their_check_and_workspace_mask_gives_check_workspaces_verdict():
    refs = _candidates()
    expected = []
    for ref in refs:  # outside the block: each reference checked alone, as its constructor does
        try:
            ref.check_workspace()
            expected.append(True)
        except ValueError:
            expected.append(False)
    expected = np.array(expected)
    assert 0.2 < expected.mean() < 0.95  # both verdicts occur
    np.testing.assert_array_equal(traj.workspace_mask(refs), expected)
    # Mixed durations are checked each at its own instants.
    longer = _candidates(20, seed=1, duration=9.0)
    mixed = refs[:40] + longer
    np.testing.assert_array_equal(traj.workspace_mask(mixed),
                                  np.concatenate([expected[:40], traj.workspace_mask(longer)]))
    far = {"start": np.array([2.0, 0.0, 0.3]), "end": np.array([2.1, 0.0, 0.3])}
    with traj.deferred_workspace_checks():
        traj.LineReference(**far)  # built unchecked
    with pytest.raises(ValueError, match="leaves the workspace"):  # outside the block the check is back
        traj.LineReference(**far)


def test_workspace_mask_rejects_only_the_references_with_a_pose_that_is_not_rigid():
    class Skewed(traj.LineReference):
        def sample(self, t):
            p, R, v, w = super().sample(t)
            return p, R * 1.01, v, w  # not a rotation: the IK's input check refuses it

    good = TASKS["line"].fixed_reference(UR3_SPEC, 6.0, "quintic")
    with traj.deferred_workspace_checks():
        bad = Skewed(duration=6.0, start=good.start, end=good.end, orientation=good.orientation)
    with pytest.raises(ValueError, match="rigid transform"):
        bad.check_workspace()
    assert not traj.batchable(bad)  # its own sample: never the line's batched positions
    np.testing.assert_array_equal(traj.workspace_mask([good, bad, good]), [True, False, True])


def test_poses_of_a_batch_are_each_references_poses_bit_for_bit():
    refs = _candidates(20)
    assert {ref.holds_orientation for ref in refs} == {True, False}  # tangent figure-eights too
    t = np.arange(151) * 0.04
    np.testing.assert_array_equal(traj.poses_of(refs, t), np.stack([ref.poses(t) for ref in refs]))


def test_tabulated_batch_is_each_references_table_bit_for_bit():
    from ur3_gym.env import laws as tracking

    refs = _candidates(15)
    for group in (refs, [r for r in refs if r.holds_orientation]):  # the held-orientation shortcut and not
        batch = tracking.tabulate_references(group, 150, 0.04)
        for b, ref in enumerate(group):
            alone = tracking.tabulate(ref.poses(np.arange(151) * 0.04), 0.04, held=False)  # every instant
            for got, expected in zip(batch, alone, strict=True):
                np.testing.assert_array_equal(got[b], expected)


def _near_boundary_poses(dh, rng, n=6000):
    """Poses of every kind for the IK: inside, outside, at the wrist singularity, straddling full stretch."""
    q = rng.uniform(-np.pi, np.pi, (n, 6))
    third = n // 3
    q[:third, 2] = 0.0  # elbow stretched, then pushed out by about the acos tolerance (1e-10 on cos q3)
    q[third : third + n // 6, 4] = rng.choice([0.0, np.pi], n // 6)  # wrist singularity
    T = kin.fk(q, dh)
    shoulder = np.array([0.0, 0.0, dh.d[0]])
    a2, a3 = abs(dh.a[1]), abs(dh.a[2])
    eps = a2 * a3 * 1e-10 / (a2 + a3) ** 2 * rng.uniform(0.5, 1.5, third)
    T[:third, :3, 3] = shoulder + (T[:third, :3, 3] - shoulder) * (1 + eps)[:, None]
    T[-third // 2 :, :3, 3] *= rng.uniform(0.5, 3.0, (third // 2, 1))  # many out of reach
    return T, third


@pytest.mark.parametrize("dh", [kin.UR3, kin.UR10E, kin.UR3_REPORT], ids=lambda d: d.name)
def test_ik_exists_is_exactly_where_ik_finds_a_branch(dh):
    from ur3_gym.kinematics.inverse import ik_exists

    T, stretched = _near_boundary_poses(dh if dh is not kin.UR3_REPORT else kin.UR3, np.random.default_rng(1))
    expected = ~np.isnan(kin.ik(T, dh)).all(axis=(-2, -1))
    got = ik_exists(T, dh)
    np.testing.assert_array_equal(got, expected)
    assert 0.05 < got[:stretched].mean() < 0.95  # the stretched poses straddle the tolerance
    np.testing.assert_array_equal(np.concatenate([ik_exists(c, dh) for c in np.array_split(T, 7)]), got)
    skewed = T.copy()
    skewed[3, :3, :3] *= 1.01
    with pytest.raises(ValueError, match="rigid transform"):  # refused as ik refuses it
        ik_exists(skewed, dh)


@pytest.mark.parametrize("dh", [kin.UR3, kin.UR5, kin.UR3_REPORT], ids=lambda d: d.name)
def test_ik_closest_each_gives_each_poses_single_solution_bit_for_bit(dh):
    from ur3_gym.kinematics.inverse import ik_closest_each

    rng = np.random.default_rng(2)
    T, _ = _near_boundary_poses(dh if dh is not kin.UR3_REPORT else kin.UR3, rng, 1500)
    q_ref = rng.uniform(-3.0, 3.0, (len(T), 6))
    alone, ok = [], []
    for pose, ref in zip(T, q_ref, strict=True):
        try:
            alone.append(kin.ik_closest(pose, ref, dh))
            ok.append(True)
        except kin.UnreachablePoseError:
            ok.append(False)
    ok = np.array(ok)
    np.testing.assert_array_equal(ik_closest_each(T[ok], q_ref[ok], dh), np.array(alone))
    # The batched ik_closest rounds differently on part of them: why the starts go through ik_closest_each.
    assert not np.array_equal(kin.ik_closest(T[ok], q_ref[ok], dh), np.array(alone))
    with pytest.raises(kin.UnreachablePoseError, match="poses have no IK solution"):
        ik_closest_each(T[:40], q_ref[:40], dh) if not ok[:40].all() else ik_closest_each(T, q_ref, dh)
