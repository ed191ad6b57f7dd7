"""Held-out suites: disjoint from every training seed and from each other, versioned, tagged, fast, reproducible."""

import math

import gymnasium as gym
import numpy as np
import pytest
from conftest import exact_path_of_poses  # the reference IK walk, one call per instant
from gymnasium.utils import seeding

import ur3_gym
from ur3_gym import kinematics as kin
from ur3_gym import suites
from ur3_gym.robots import ROBOTS, UR3_SPEC
from ur3_gym.tasks import TASKS

TRAIN_SEEDS = range(2000)


def _pcg_inc(seed_seq) -> int:
    return np.random.PCG64(seed_seq).state["state"]["inc"]


def test_seed_sequences_have_a_spawn_key_no_training_seed_has():
    # What training draws from: Gymnasium's np_random(seed), i.e. SeedSequence(seed) with an empty spawn key.
    rng, _ = seeding.np_random(7)
    assert rng.bit_generator.seed_seq.spawn_key == () and rng.bit_generator.seed_seq.entropy == 7
    train_pools = {tuple(np.random.SeedSequence(s).pool) for s in TRAIN_SEEDS}
    train_incs = {_pcg_inc(np.random.SeedSequence(s)) for s in TRAIN_SEEDS}
    held_out = {}
    for env_id in ur3_gym.ENV_IDS:
        for name, size in suites.SUITE_SIZES.items():
            # A near-singular suite draws a few candidates per reference: its streams run past its size.
            for i in range(size if size == suites.SUITE_SIZE else 20 * size):
                ss = suites.suite_seed_sequence(env_id, name, i)
                assert len(ss.spawn_key) == 3 and ss.spawn_key[1] == suites.SUITE_VERSION[env_id]
                held_out[(env_id, name, i)] = (tuple(ss.pool), _pcg_inc(ss))
    pools = [p for p, _ in held_out.values()]
    incs = [c for _, c in held_out.values()]
    assert len(set(pools)) == len(pools) and len(set(incs)) == len(incs)  # every reference its own stream
    assert not train_pools & set(pools)
    assert not train_incs & set(incs)  # a training generator never runs into a suite's stream


@pytest.mark.parametrize("env_id", ur3_gym.ENV_IDS)
def test_suites_differ_from_the_training_draws_and_from_each_other(env_id):
    val, test = suites.suite(env_id, "validation"), suites.suite(env_id, "test")
    assert len(val) == len(test) == suites.SUITE_SIZE >= 100
    starts = np.concatenate([val.poses[:, 0, :3, 3], test.poses[:, 0, :3, 3]])
    # Validation and test share no reference (nor any start point).
    gaps = np.linalg.norm(val.poses[:, None, 0, :3, 3] - test.poses[None, :, 0, :3, 3], axis=-1)
    assert gaps.min() > 1e-6
    # The training env with randomize=True (first episode of seeds 0..49) starts on none of them.
    env = gym.make(env_id, sim="kinematic", randomize=True)
    try:
        for seed in range(50):
            env.reset(seed=seed)
            first = env.unwrapped.table.T[0, :3, 3]
            assert np.linalg.norm(starts - first, axis=-1).min() > 1e-6, seed
    finally:
        env.close()


def test_suite_is_the_task_distribution_tabulated_for_the_env():
    env_id = ur3_gym.ENV_IDS[1]
    task = next(t for t in TASKS.values() if t.env_id == env_id)
    s = suites.suite(env_id, "test", size=3)
    ref = task.random_reference(np.random.default_rng(suites.suite_seed_sequence(env_id, "test", 2)), UR3_SPEC,
                                task.duration_for(UR3_SPEC), "quintic")  # fmt: skip
    n_steps = round(task.duration_for(UR3_SPEC) * 25)
    assert s.poses.shape == (3, n_steps + 1, 4, 4)
    np.testing.assert_array_equal(s.poses[2], ref.poses(np.arange(n_steps + 1) / 25.0))
    # A prefix: the first K references do not depend on the size asked for.
    np.testing.assert_array_equal(suites.suite(env_id, "test", size=5).poses[:3], s.poses)
    # Other configurations: another robot, duration and frequency.
    other = suites.suite(env_id, "test", size=2, robot="ur10", duration=3.0, control_freq=10.0)
    assert other.poses.shape == (2, 31, 4, 4)
    assert not other.poses.flags.writeable
    # The env tracks it as given.
    env = gym.make(env_id, sim="kinematic")
    try:
        env.reset(seed=0, options={"reference": s.poses[0]})
        np.testing.assert_allclose(env.unwrapped.table.T, s.poses[0])
        assert suites.suite_for_env(env, "test", 3).poses is s.poses  # the cache
    finally:
        env.close()


@pytest.mark.parametrize("robot", ["ur3", "ur10"])
def test_tags_come_from_the_exact_joint_path(robot):
    spec = ROBOTS[robot]
    env_id = ur3_gym.ENV_IDS[2]
    s = suites.suite(env_id, "validation", size=6, robot=robot)
    q, valid = suites.exact_joint_paths(np.asarray(s.poses), spec)
    for j in range(len(s)):
        assert valid[j].all()
        ref = exact_path_of_poses(s.poses[j], spec)
        np.testing.assert_allclose(q[j], ref, atol=1e-12)
        np.testing.assert_allclose(kin.fk(q[j], spec.dh), s.poses[j], atol=1e-9)
        tags = s.tags[j]
        assert tags.wrist_deg == pytest.approx(math.degrees(math.asin(np.abs(np.sin(ref[:, 4])).min())))
        assert tags.elbow_deg == pytest.approx(math.degrees(math.asin(np.abs(np.sin(ref[:, 2])).min())))
        ratio = (np.abs(np.diff(ref, axis=0)) * 25.0 / spec.qd_max_array).max()
        assert tags.max_speed_ratio == pytest.approx(ratio)
        # The shoulder factor of det J: det J = a2 a3 s3 s5 * factor, checked against the Jacobian itself.
        J = kin.jacobian(ref, spec.dh)
        factor = np.abs(np.linalg.det(J) / (spec.dh.a[1] * spec.dh.a[2] * np.sin(ref[:, 2]) * np.sin(ref[:, 4])))
        assert tags.shoulder_m == pytest.approx(factor.min(), rel=1e-6)
        expect_hard = min(tags.wrist_deg, tags.elbow_deg) < suites.HARD_SINGULARITY_DEG or ratio > 1.0
        assert tags.hard == expect_hard


def test_fixed_line_is_tagged_as_the_task_says():
    # Independent reference: the fixed line passes within 1 deg of the wrist singularity (tests/test_tasks.py).
    task = next(iter(TASKS.values()))
    dur = task.duration_for(UR3_SPEC)
    T = task.fixed_reference(UR3_SPEC, dur, "quintic").poses(np.arange(round(dur * 25) + 1) / 25)
    (tags,) = suites.difficulty_tags(T[None], UR3_SPEC, 0.04)
    assert tags.wrist_deg == pytest.approx(1.0, abs=0.15) and tags.hard and tags.feasible
    assert tags.max_speed_ratio < 1.0


def test_an_unreachable_instant_marks_the_path_infeasible():
    task = next(iter(TASKS.values()))
    dur = task.duration_for(UR3_SPEC)
    T = task.fixed_reference(UR3_SPEC, dur, "quintic").poses(np.arange(round(dur * 25) + 1) / 25)
    far = T.copy()
    far[200:, :3, 3] = [2.0, 0.0, 0.2]  # 2 m away: beyond reach from instant 200 on
    q, valid = suites.exact_joint_paths(np.stack([T, far]), UR3_SPEC)
    assert valid[0].all() and valid[1, :200].all() and not valid[1, 200:].any()
    tags = suites.difficulty_tags(np.stack([T, far]), UR3_SPEC, 0.04)
    assert tags[0].feasible and not tags[1].feasible and tags[1].hard


def test_bad_input():
    with pytest.raises(ValueError, match="expected one of"):
        suites.suite(ur3_gym.ENV_IDS[0], "train")
    with pytest.raises(ValueError, match="no suite"):
        suites.suite("CartPole-v1", "test")
    with pytest.raises(ValueError, match="suite size"):
        suites.suite(ur3_gym.ENV_IDS[0], "test", size=0)
    with pytest.raises(ValueError, match="fixed suite draws nothing"):
        suites.suite_seed_sequence(ur3_gym.ENV_IDS[0], "fixed", 0)
    with pytest.raises(ValueError, match="expected one of"):
        suites.check_suite_name("tset")


# ------------------------------------------------------------------------------------------- suite indices

# The first reference of each suite as it was drawn when the suites were first released (start and end flange
# positions on the UR3 at the default settings). No change to the registry may move them.
FIRST_REFERENCE = {
    ("UR3LineTracking-v0", "validation"): ([-0.35136104109114363, -0.11198815945910537, 0.3871641195868005],
                                           [-0.23330538853524485, -0.13513360395980534, 0.365618160541956]),
    ("UR3LineTracking-v0", "test"): ([0.10176628234774047, 0.28488805669621786, 0.2722159346732401],
                                     [0.24115752000460217, 0.28803054756924973, 0.28321871766789414]),
    ("UR3CircleTracking-v0", "validation"): ([0.03834574183798903, 0.28185440614346513, 0.4297512903216597],
                                             [0.03834574183798903, 0.2818544061434651, 0.4297512903216597]),
    ("UR3CircleTracking-v0", "test"): ([-0.09973286633122763, -0.3089559716111298, 0.15520352219329697],
                                       [-0.09973286633122767, -0.30895597161112975, 0.15520352219329697]),
    ("UR3FigureEightTracking-v0", "validation"): ([-0.017229104149035595, -0.333381294784856, 0.26442752665464214],
                                                  [-0.017229104149035574, -0.333381294784856, 0.2644275266546421]),
    ("UR3FigureEightTracking-v0", "test"): ([0.28158416066711195, 0.10791370939819146, 0.21636099339120599],
                                            [0.28158416066711195, 0.10791370939819146, 0.21636099339120596]),
}  # fmt: skip
# The spawn-key index each task's suites were first drawn with (its position in the registry then).
FIRST_INDEX = {"UR3LineTracking-v0": 0, "UR3CircleTracking-v0": 1, "UR3FigureEightTracking-v0": 2}


@pytest.fixture
def fresh_suite_cache():
    """Tabulate the suites anew in the test (the per-process cache would hide a change) and after it."""
    suites._suite.cache_clear()
    yield
    suites._suite.cache_clear()


def _assert_first_references_unchanged():
    for (env_id, name), (start, end) in FIRST_REFERENCE.items():
        poses = suites.suite(env_id, name, size=1).poses[0]
        np.testing.assert_allclose(poses[0, :3, 3], start, rtol=0, atol=1e-12, err_msg=f"{env_id} {name}")
        np.testing.assert_allclose(poses[-1, :3, 3], end, rtol=0, atol=1e-12, err_msg=f"{env_id} {name}")


def test_each_task_has_its_first_suite_index_and_the_same_suites(fresh_suite_cache):
    assert suites.SUITE_INDEX == FIRST_INDEX
    assert set(suites.SUITE_INDEX) == set(ur3_gym.ENV_IDS)
    assert len(set(suites.SUITE_INDEX.values())) == len(suites.SUITE_INDEX)  # never two tasks on one stream
    for env_id, index in FIRST_INDEX.items():
        for name in ("validation", "test"):
            for i in (0, 1, 99):
                first = np.random.SeedSequence(
                    entropy=suites.SUITE_ENTROPY[name], spawn_key=(index, suites.SUITE_VERSION[env_id], i)
                )
                ss = suites.suite_seed_sequence(env_id, name, i)
                assert (ss.entropy, ss.spawn_key) == (first.entropy, first.spawn_key)
                np.testing.assert_array_equal(ss.generate_state(4), first.generate_state(4))
    _assert_first_references_unchanged()


class _SpiralTask(type(TASKS["line"])):
    """A new task (the line's references under another name), to add to the registry."""

    name = "spiral"
    env_name = "Spiral"


def test_a_task_added_anywhere_in_the_registry_redraws_no_suite(monkeypatch, fresh_suite_cache):
    spiral = _SpiralTask()
    # Put first: under a registry-order index every other task's suites would move by one.
    monkeypatch.setattr(suites, "TASKS", {"spiral": spiral, **TASKS})
    _assert_first_references_unchanged()
    # The new task has no suite until it is given an index of its own.
    with pytest.raises(ValueError, match=r"env 'UR3SpiralTracking-v0': no suite index; add it to .*SUITE_INDEX"):
        suites.suite(spiral.env_id, "test", size=1)
    with pytest.raises(ValueError, match="no suite index"):
        suites.suite_seed_sequence(spiral.env_id, "validation", 0)
    with pytest.raises(ValueError, match=r"env 'UR3NoSuchTracking-v0': no suite; expected one of"):
        suites.suite_seed_sequence("UR3NoSuchTracking-v0", "validation", 0)


# ------------------------------------------------------------------------------------------- near-singular suites

NEAR = 6  # references a task checked here (each costs a search of a few candidates)


def _joint2_axis(q, dh):
    """Joint 2's axis in the base frame at joints q (6,): z of DH frame 1, from the transforms of frame 0 and 1."""
    a = dh.alpha[0]
    c1, s1 = math.cos(q[0] + dh.offset[0]), math.sin(q[0] + dh.offset[0])
    return np.array([s1 * math.sin(a), -c1 * math.sin(a), math.cos(a)])


@pytest.mark.parametrize("env_id", ur3_gym.ENV_IDS)
def test_near_singular_references_are_feasible_and_pass_the_singularity_in_the_window(env_id):
    """Checked from the poses: an IK walk of its own, the geometry of the singularity, the speed limits."""
    task = next(t for t in TASKS.values() if t.env_id == env_id)
    held = suites.suite(env_id, "near-singular-test", NEAR)
    assert len(held) == NEAR and held.hard.all()
    _assert_near_singular(held.poses, task.near_singularity)


def _assert_near_singular(references, singularity: str) -> None:
    """Each reference's poses (n, 4, 4) feasible, within the speed limits, passing the singularity in the window."""
    dh, dt = UR3_SPEC.dh, 1.0 / 25.0
    low, high = suites.NEAR_SINGULAR_DEG
    for poses in references:
        q = exact_path_of_poses(poses, UR3_SPEC)  # raises where an instant has no solution
        np.testing.assert_allclose(kin.fk(q, dh), poses, rtol=0, atol=1e-9)  # the walk is exact
        assert (np.abs(np.diff(q, axis=0)) / dt <= UR3_SPEC.qd_max_array * (1 + 1e-9)).all()
        if singularity == "wrist":
            # The wrist singularity: the tool axis along the shoulder axes (joint 2's); the angle between them.
            z = poses[:, :3, 2]
            axis = np.array([_joint2_axis(qk, dh) for qk in q])
            angle = np.degrees(np.arcsin(np.clip(np.linalg.norm(np.cross(z, axis), axis=1), 0, 1)))
        else:
            # The elbow singularity: the arm stretched; its angle from the shoulder-to-wrist distance (cosine law).
            frames = kin.frames(q, dh)
            shoulder, wrist = frames[:, 1, :3, 3], frames[:, 3, :3, 3]
            along = frames[:, 1, :3, 2]  # the parallel axes of joints 2 to 4
            gap = wrist - shoulder
            gap -= np.sum(gap * along, axis=1)[:, None] * along  # in the arm's plane
            r2 = np.sum(gap**2, axis=1)
            a2, a3 = dh.a[1], dh.a[2]
            angle = np.degrees(np.arccos(np.clip((r2 - a2**2 - a3**2) / (2 * a2 * a3), -1, 1)))
        assert low - 1e-6 <= angle.min() <= high + 1e-6, (singularity, angle.min())


def _desired_poses(env, seed: int) -> np.ndarray:
    """The desired flange pose of every instant of an episode (the analytic IK drives; the reference is the env's)."""
    from ur3_gym import controllers

    policy = controllers.make("analytic-ik", env)
    obs, info = env.reset(seed=seed)
    poses, done = [info["desired_pose"]], False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy.predict(obs)[0])
        poses.append(info["desired_pose"])
        done = terminated or truncated
    return np.array(poses)


@pytest.mark.parametrize("env_id", ur3_gym.ENV_IDS)
def test_the_near_singular_reference_distribution_trains_where_the_near_singular_suites_test(env_id):
    """reference_distribution="near-singular": the env's own draws pass the singularity in the suites' window."""
    task = next(t for t in TASKS.values() if t.env_id == env_id)
    env = gym.make(env_id, sim="kinematic", randomize=True, reference_distribution="near-singular")
    drawn = [_desired_poses(env, seed) for seed in (3, 4)]
    _assert_near_singular(drawn, task.near_singularity)
    assert not np.allclose(drawn[0][0], drawn[1][0])
    np.testing.assert_array_equal(_desired_poses(env, 3), drawn[0])  # same seed, same reference
    # A vector env's row i is the single env reset with seed + i: its observations bit for bit.
    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", sim="kinematic",
                        randomize=True, reference_distribution="near-singular")  # fmt: skip
    rows, _ = venv.reset(seed=3)
    obs, _ = env.reset(seed=4)
    action = np.full(6, 0.1, dtype=np.float32)
    for _ in range(5):
        np.testing.assert_array_equal(rows[1], obs)
        rows, *_ = venv.step(np.stack([action, action]))
        obs, *_ = env.step(action)
    env.close()
    venv.close()


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"reference_distribution": "near-singular"}, "needs randomize=True, got randomize=False"),
    ({"randomize": True, "reference_distribution": "singular"}, r"expected one of \['task', 'near-singular'\]"),
])  # fmt: skip
def test_bad_reference_distribution_is_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("UR3LineTracking-v0", sim="kinematic", **kwargs)


def test_near_singular_suites_are_prefixes_of_themselves_and_their_own_draws():
    env_id = ur3_gym.ENV_IDS[0]
    short = suites.suite(env_id, "near-singular-validation", 2)
    longer = suites.suite(env_id, "near-singular-validation", 4)
    np.testing.assert_array_equal(short.poses, longer.poses[:2])
    test = suites.suite(env_id, "near-singular-test", 2)
    assert not np.allclose(test.poses[0, 0], short.poses[0, 0])
    assert suites.SUITE_SIZES["near-singular-test"] >= 50
    with pytest.raises(ValueError, match=r"suite size of 'near-singular-test': expected 1\.\.50, got 51"):
        suites.suite(env_id, "near-singular-test", 51)


def test_the_evaluation_scores_a_near_singular_suite():
    from ur3_gym.evaluation import EvaluationConfig, evaluate

    records = evaluate(EvaluationConfig(["UR3LineTracking-v0"], ["analytic-ik"], sims=("kinematic",),
                                        suites=("near-singular-test",), suite_size=2, plots=False))  # fmt: skip
    (record,) = records
    assert record["suite"] == "near-singular-test" and record["episodes"] == 2
    # The analytic IK follows a feasible path exactly on the ideal arm, near the singularity too.
    assert record["statistics"]["rms_position_error_m"]["mean"] < 1e-6
