"""The task registry and the fixed references on every robot: reachable, within the speed limits, equally hard."""

import math
import pathlib
import re

import numpy as np
import pytest
from conftest import exact_path_of_poses

import ur3_gym
from ur3_gym import kinematics as kin
from ur3_gym.robots import ROBOTS, UR3_SPEC
from ur3_gym.tasks import TASKS, get_task
from ur3_gym.tasks import references as traj
from ur3_gym.tasks.base import reach_scale, speed_scale
from ur3_gym.tasks.figure_eight import FigureEightReference

PACKAGE = pathlib.Path(ur3_gym.__file__).parent


def exact_joint_path(ref, robot, dt=0.04):
    """The joints that track ``ref`` exactly: IK at each control instant on the branch nearest the last."""
    return exact_path_of_poses(ref.poses(np.arange(round(ref.duration / dt) + 1) * dt), robot)


def test_registry_generates_ids_and_no_module_branches_on_a_task_name():
    assert ur3_gym.ENV_IDS == tuple(task.env_id for task in TASKS.values())
    assert get_task("figure_eight").env_id == "UR3FigureEightTracking-v0"
    with pytest.raises(ValueError, match="task: expected one of"):
        get_task("spiral")
    # Outside its own module and the registry, no code names a task.
    names = "|".join(TASKS)
    for path in PACKAGE.rglob("*.py"):
        if path.parent.name == "tasks":
            continue
        text = path.read_text()
        assert not re.search(rf"""["']({names})["']""", text), f"{path} names a task"


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("task", TASKS)
def test_fixed_reference_is_exactly_trackable_within_the_speed_limits(task, robot):
    spec = ROBOTS[robot]
    t = TASKS[task]
    ref = t.fixed_reference(spec, t.duration_for(spec), "quintic")
    path = exact_joint_path(ref, spec)
    np.testing.assert_allclose(kin.fk(path[-1], spec.dh), ref.poses(ref.duration), atol=1e-9)
    speeds = np.abs(np.diff(path, axis=0)).max(axis=0) / 0.04
    assert np.all(speeds < spec.qd_max_array), speeds / spec.qd_max_array
    assert np.all(path >= spec.q_min_array) and np.all(path <= spec.q_max_array)


# What makes each fixed reference hard, the same on every robot (documented in the task modules).
@pytest.mark.parametrize("robot", ROBOTS)
def test_line_passes_one_degree_from_the_wrist_singularity(robot):
    spec = ROBOTS[robot]
    ref = TASKS["line"].fixed_reference(spec, TASKS["line"].duration_for(spec), "quintic")
    assert np.abs(np.sin(exact_joint_path(ref, spec)[:, 4])).min() == pytest.approx(math.sin(math.radians(1)), abs=2e-3)


@pytest.mark.parametrize("robot", ROBOTS)
def test_circle_stays_far_from_every_singularity(robot):
    spec = ROBOTS[robot]
    path = exact_joint_path(TASKS["circle"].fixed_reference(spec, TASKS["circle"].duration_for(spec), "quintic"), spec)
    assert np.abs(np.sin(path[:, 4])).min() > 0.99
    assert np.abs(np.sin(path[:, 2])).min() > 0.7


@pytest.mark.parametrize("robot", ROBOTS)
def test_figure_eight_stretches_the_elbow_to_13_degrees(robot):
    spec = ROBOTS[robot]
    task = TASKS["figure_eight"]
    path = exact_joint_path(task.fixed_reference(spec, task.duration_for(spec), "quintic"), spec)
    assert math.degrees(np.abs(path[:, 2]).min()) == pytest.approx(13.1, abs=0.1)


def test_scaling_rules():
    assert reach_scale(UR3_SPEC) == 1.0 and speed_scale(UR3_SPEC) == 1.0
    ur10 = ROBOTS["ur10"]
    assert reach_scale(ur10) == pytest.approx((0.612 + 0.5723) / (0.24365 + 0.21325))
    assert speed_scale(ur10) == pytest.approx(2.0)  # wrists 180 deg/s against the UR3's 360
    assert TASKS["circle"].duration_for(ur10) == pytest.approx(12.0)


def test_figure_eight_geometry():
    ref = FigureEightReference(
        duration=4.0, center=np.array([-0.3, -0.1, 0.2]), half_length=0.08, axis=np.array([0.0, 2.0, 0.0])
    )
    p, R, v, _ = ref.sample(np.array([0.0, 1.0, 2.0, 3.0, 4.0]))
    # Crossing point at the start, middle and end; the tips at a quarter and three quarters (quintic timing
    # is symmetric, s(T/4) is not 1/4, so check the tips by the extreme over a fine grid instead).
    np.testing.assert_allclose(p[[0, 2, 4]], np.tile([-0.3, -0.1, 0.2], (3, 1)), atol=1e-12)
    fine = ref.sample(np.linspace(0, 4, 4001))[0]
    assert fine[:, 1].max() == pytest.approx(-0.1 + 0.08, abs=1e-6)
    assert fine[:, 1].min() == pytest.approx(-0.1 - 0.08, abs=1e-6)
    assert np.abs(fine[:, 0] + 0.3).max() == pytest.approx(0.04, abs=1e-6)  # half-width a / 2
    np.testing.assert_allclose(fine[:, 2], 0.2, atol=1e-12)
    np.testing.assert_allclose(R[1], R[0])


def test_tasks_draw_random_references_inside_each_robots_workspace():
    for task in TASKS.values():
        for name, spec in ROBOTS.items():
            ref = task.random_reference(np.random.default_rng(0), spec, 4.0, "quintic")
            p = ref.poses(np.linspace(0, 4.0, 21))[:, :3, 3]
            r = np.hypot(p[:, 0], p[:, 1])
            assert r.max() < 2 * spec.workspace.radius[1], name  # the start is drawn inside, the path near


def _one_at_a_time(task, rng, robot, duration):
    """The rejection loop of a reset alone, written out: candidates until one passes ``check_workspace``."""
    drawn = 0
    while True:
        drawn += 1
        try:
            with traj.deferred_workspace_checks():
                ref = task.random_candidate(rng, robot, duration, "quintic")
            ref.check_workspace()  # outside the block: the check of a reference built alone
            return ref, drawn
        except ValueError:
            continue


@pytest.mark.parametrize("robot", ["ur3", "ur10"])
@pytest.mark.parametrize("task", TASKS)
def test_a_batch_of_draws_rejects_and_redraws_as_each_generator_alone(task, robot):
    """``random_references`` of 80 generators: each reference and each generator's state as drawn alone.

    Against the plain rejection loop, candidate by candidate: the same references (their poses bit for bit),
    the generators left in the same states, and rejections among them (so the redraws are exercised).
    """
    spec, t = ROBOTS[robot], TASKS[task]
    seeds = range(100, 180)
    batch_rngs = [np.random.default_rng(s) for s in seeds]
    batch = t.random_references(batch_rngs, spec, 6.0, "quintic")
    times = np.linspace(0.0, 6.0, 31)
    total = 0
    for s, ref, rng in zip(seeds, batch, batch_rngs, strict=True):
        alone_rng = np.random.default_rng(s)
        alone, drawn = _one_at_a_time(t, alone_rng, spec, 6.0)
        total += drawn
        assert type(ref) is type(alone)
        np.testing.assert_array_equal(ref.poses(times), alone.poses(times))
        assert rng.bit_generator.state == alone_rng.bit_generator.state
    assert total > len(batch)  # candidates were rejected and redrawn


def test_a_generator_given_twice_draws_its_references_in_turn():
    # Two envs sharing one generator: the batch draws them one after the other, as two resets in a row would.
    task = TASKS["circle"]
    shared = np.random.default_rng(5)
    a, b = task.random_references([shared, shared], UR3_SPEC, 4.0, "quintic")
    rng = np.random.default_rng(5)
    first, second = (task.random_reference(rng, UR3_SPEC, 4.0, "quintic") for _ in range(2))
    np.testing.assert_array_equal(a.poses(1.0), first.poses(1.0))
    np.testing.assert_array_equal(b.poses(1.0), second.poses(1.0))
    assert shared.bit_generator.state == rng.bit_generator.state
