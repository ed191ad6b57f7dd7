"""References: derivatives against finite differences, timing laws, workspace checks, benchmark claims."""

import math

import numpy as np
import pytest

from ur3_gym import kinematics as kin
from ur3_gym import trajectories as traj
from ur3_gym.robots import UR3_SPEC
from ur3_gym.tasks import TASKS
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
    np.testing.assert_allclose(p[2], [-0.25, 0.05, 0.3], atol=1e-15)
    np.testing.assert_allclose(p[1], [-0.275, -0.025, 0.25], atol=1e-15)  # symmetric timing: midpoint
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
