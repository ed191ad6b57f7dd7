"""User references through reset(options=...): arrays and callables, the workspace checks, and tracking them."""

import math

import gymnasium as gym
import numpy as np
import pytest

import ur3_gym  # noqa: F401  (registers the ids)
from ur3_gym import kinematics as kin
from ur3_gym.controllers import AnalyticIK
from ur3_gym.env.observation import obs_slice
from ur3_gym.tasks.references import TOOL_DOWN


def helix(t: float) -> np.ndarray:
    """A helix about the vertical at x = -0.3 m, y = -0.1 m: r = 5 cm, two turns while rising 8 cm in 4 s."""
    phi = 2 * math.pi * t / 2.0
    T = np.eye(4)
    T[:3, :3] = TOOL_DOWN
    T[:3, 3] = [-0.30 + 0.05 * math.cos(phi), -0.10 + 0.05 * math.sin(phi), 0.15 + 0.02 * t]
    return T


@pytest.fixture
def env():
    e = gym.make("UR3LineTracking-v0", sim="kinematic", duration=4.0)
    yield e
    e.close()


def test_array_reference_sets_episode_length_and_desired_poses(env):
    poses = np.stack([helix(k * 0.04) for k in range(51)])  # 50 steps, not the env's 100
    obs, info = env.reset(seed=0, options={"reference": poses})
    np.testing.assert_allclose(info["desired_pose"], poses[0], atol=1e-12)
    np.testing.assert_allclose(obs[obs_slice("desired_position")], poses[1][:3, 3], atol=1e-6)
    for k in range(1, 51):
        obs, _, terminated, truncated, info = env.step(np.zeros(6, dtype=np.float32))
        np.testing.assert_allclose(info["desired_pose"], poses[k], atol=1e-12)
        assert truncated == (k == 50) and not terminated
    # The next reset without options goes back to the env's own reference.
    _, info = env.reset()
    assert env.unwrapped.n_steps == 100


def test_analytic_ik_tracks_a_user_helix(env):
    policy = AnalyticIK(env.unwrapped.robot, env.unwrapped.dt)
    obs, info = env.reset(seed=0, options={"reference": helix})
    errors = [info["position_error"]]
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
        errors.append(info["position_error"])
        done = terminated or truncated
    assert not terminated and len(errors) == 101
    # Float32 observations of the desired pose bound the error, far below 1 um.
    assert max(errors) <= 1e-6


def test_callable_and_array_give_the_same_episode(env):
    a, _ = env.reset(seed=0, options={"reference": helix})
    b, _ = env.reset(seed=0, options={"reference": np.stack([helix(k * 0.04) for k in range(101)])})
    np.testing.assert_array_equal(a, b)


def _bad(poses, index, value):
    poses = poses.copy()
    poses[index] = value
    return poses


GOOD = np.stack([helix(k * 0.04) for k in range(101)])
FAR = np.eye(4)
FAR[:3, 3] = [-0.9, 0.0, 0.2]
LOW = np.eye(4)
LOW[:3, :3] = TOOL_DOWN
LOW[:3, 3] = [-0.3, -0.1, -0.05]
SHEAR = np.eye(4)
SHEAR[0, 1] = 0.3


@pytest.mark.parametrize(
    "poses,match",
    [
        (GOOD[:, :3], r"shape \(n_steps \+ 1, 4, 4\), got shape \(101, 3, 4\)"),
        (GOOD[:1], "expected 2 to"),
        (_bad(GOOD, 7, np.full((4, 4), np.nan)), r"instant 7 \(t = 0.280 s\).*NaN"),
        (_bad(GOOD, 12, SHEAR), r"rigid transforms; instant 12 \(t = 0.480 s\)"),
        (_bad(GOOD, 30, FAR), r"instant 30 \(t = 1.200 s\).*beyond the arm's reach"),
        (_bad(GOOD, 31, LOW), r"instant 31 \(t = 1.240 s\).*below the floor"),
        (lambda t: np.eye(3), r"\(4, 4\) pose; at t = 0.000 s"),
    ],
)
def test_bad_user_references_name_the_first_bad_instant(env, poses, match):
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options={"reference": poses})


def test_user_reference_in_the_pybullet_backend():
    env = gym.make("UR3CircleTracking-v0", sim="pybullet")
    try:
        _, info = env.reset(seed=0, options={"reference": GOOD[:11]})
        assert info["position_error"] < 1e-9
        for _ in range(10):
            _, _, _, truncated, _ = env.step(np.zeros(6, dtype=np.float32))
        assert truncated
    finally:
        env.close()


def test_reference_poses_are_in_the_dh_base_frame(env):
    # The flange at the start is exactly the first pose, by the kinematics of the DH base frame.
    obs, _ = env.reset(seed=0, options={"reference": helix})
    np.testing.assert_allclose(kin.fk(obs[obs_slice("q")].astype(float)), helix(0.0), atol=1e-6)
