"""The native vector env: Gymnasium's vector API, equivalence with the single env, and the SB3 adapter."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import ur3_gym
from ur3_gym.env.core import INFO_KEYS
from ur3_gym.env.observation import obs_slice
from ur3_gym.robots import ROBOTS

N = 4


def make_vec(env_id="UR3LineTracking-v0", n=N, **kwargs):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", sim="kinematic", **kwargs)


@pytest.mark.parametrize("randomize", [False, True])
@pytest.mark.parametrize("env_id", ur3_gym.ENV_IDS)
def test_every_sub_env_follows_the_single_env(env_id, randomize):
    """Same seeds and actions, full episodes with resets: sub-env i equals a single env seeded with s + i.

    The joints are bit-identical (the same integration of the same actions). The errors and rewards agree to
    1e-12, not bit for bit: a single env's kinematics runs on Python floats and a batch's on vectorised numpy,
    the same algebra rounded in a different order (measured: at most a few 1e-15). The float32 observations
    agree to one unit in the last place for the same reason.
    """
    kwargs = {"randomize": randomize, "init_noise": 0.02, "duration": 1.2}
    venv = make_vec(env_id, **kwargs)
    envs = [gym.make(env_id, sim="kinematic", **kwargs) for _ in range(N)]
    try:
        vobs, vinfo = venv.reset(seed=10)
        for i, env in enumerate(envs):
            obs, info = env.reset(seed=10 + i)
            np.testing.assert_array_max_ulp(vobs[i], obs, maxulp=1)
        rng = np.random.default_rng(0)
        pending = [False] * N
        resets = 0
        for _ in range(100):  # 30 steps an episode: several autoresets per env
            actions = rng.uniform(-1.2, 1.2, (N, 6)).astype(np.float32) * 0.4
            vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions)
            for i, env in enumerate(envs):
                if pending[i]:  # NEXT_STEP autoreset: this step resets env i and ignores its action
                    obs, info = env.reset()
                    reward, terminated, truncated = 0.0, False, False
                    resets += 1
                else:
                    obs, reward, terminated, truncated, info = env.step(actions[i])
                pending[i] = terminated or truncated
                assert (vterm[i], vtrunc[i]) == (terminated, truncated)
                np.testing.assert_array_equal(venv.unwrapped.core.q[i], env.unwrapped.joint_state()[0])
                np.testing.assert_array_max_ulp(vobs[i], obs, maxulp=1)
                assert abs(vrew[i] - reward) <= 1e-12
                for key in ("position_error", "orientation_error"):
                    assert abs(vinfo[key][i] - info[key]) <= 1e-12
                for key in ("desired_pose", "actual_pose", "q"):
                    np.testing.assert_allclose(vinfo[key][i], info[key], rtol=0, atol=1e-12)
                assert vinfo["is_success"][i] == info["is_success"]
                assert vinfo["action_clipped"][i] == info["action_clipped"]
        assert resets >= 2 * N
    finally:
        venv.close()
        for env in envs:
            env.close()


def test_vector_api():
    venv = make_vec("UR3CircleTracking-v0", n=3)
    try:
        assert isinstance(venv, gym.vector.VectorEnv)
        assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        assert venv.observation_space.shape == (3, 39) and venv.action_space.shape == (3, 6)
        assert venv.single_observation_space.shape == (39,)
        obs, info = venv.reset(seed=0)
        assert venv.observation_space.contains(obs)
        obs, reward, terminated, truncated, info = venv.step(np.zeros((3, 6), dtype=np.float32))
        assert reward.shape == (3,) and terminated.dtype == bool and truncated.dtype == bool
        for key in ("position_error", "orientation_error", "is_success", "time", "action_clipped"):
            assert info[key].shape == (3,) and info[f"_{key}"].all()
        np.testing.assert_allclose(info["time"], 0.04)
        with pytest.raises(ValueError, match=r"actions: expected shape \(3, 6\)"):
            venv.step(np.zeros((2, 6)))
        bad = np.zeros((3, 6))
        bad[1, 2] = np.nan
        with pytest.raises(ValueError, match="1 of 3 envs have NaN or inf .first: env 1"):
            venv.step(bad)
    finally:
        venv.close()


def test_step_before_reset_and_pybullet_are_clear_errors():
    venv = make_vec()
    with pytest.raises(RuntimeError, match="before reset"):
        venv.step(np.zeros((N, 6)))
    venv.close()
    with pytest.raises(ValueError, match="vectorization_mode='async', sim='pybullet'"):
        gym.make_vec("UR3LineTracking-v0", num_envs=2, vectorization_mode="vector_entry_point", sim="pybullet")


def test_pybullet_runs_in_subprocess_envs():
    venv = gym.make_vec("UR3LineTracking-v0", num_envs=2, vectorization_mode="async", sim="pybullet")
    try:
        obs, _ = venv.reset(seed=0)
        obs, reward, *_ = venv.step(np.zeros((2, 6), dtype=np.float32))
        assert obs.shape == (2, 39) and np.all(reward <= 0)
    finally:
        venv.close()


def test_same_step_autoreset_gives_final_observations():
    venv = make_vec(n=2, duration=0.2, autoreset_mode="SameStep")
    try:
        venv.reset(seed=0)
        for _ in range(4):
            obs, _, _, truncated, info = venv.step(np.zeros((2, 6)))
            assert not truncated.any() and "final_obs" not in info
        obs, _, _, truncated, info = venv.step(np.zeros((2, 6)))
        assert truncated.all() and info["_final_obs"].all()
        assert info["final_obs"][0][obs_slice("phase")][0] == 1.0  # the last observation of the episode
        assert obs[0, obs_slice("phase")][0] == 0.0  # and already the first of the next
        assert info["final_info"]["time"][0] == pytest.approx(0.2)
    finally:
        venv.close()


def test_user_references_per_env_and_reset_mask():
    venv = make_vec(n=2, duration=1.0)
    single = gym.make("UR3LineTracking-v0", sim="kinematic", duration=1.0)
    try:
        venv.reset(seed=0)
        single.reset(seed=0)
        # Env 1 gets a user reference: the next 8 poses of the fixed line, one step ahead.
        poses = np.stack([single.step(np.zeros(6, dtype=np.float32))[4]["desired_pose"] for _ in range(8)])
        obs, info = venv.reset(options={"reference": [None, poses], "reset_mask": np.array([False, True])})
        np.testing.assert_allclose(obs[1, obs_slice("desired_position")], poses[1, :3, 3], atol=1e-6)
        np.testing.assert_allclose(info["desired_pose"][1], poses[0], rtol=0, atol=1e-12)
        for k in range(1, 8):
            _, _, _, truncated, info = venv.step(np.zeros((2, 6)))
            np.testing.assert_allclose(info["desired_pose"][1], poses[k], rtol=0, atol=1e-12)  # its own poses
            np.testing.assert_allclose(info["desired_pose"][0], single.unwrapped.table.T[k], rtol=0, atol=1e-12)
        assert truncated.tolist() == [False, True]  # env 1's episode lasted 7 steps
        with pytest.raises(ValueError, match="a list of 2"):
            venv.reset(options={"reference": [poses]})
    finally:
        venv.close()
        single.close()


@pytest.mark.parametrize("robot", ROBOTS)
def test_every_robot_batches(robot):
    venv = make_vec("UR3FigureEightTracking-v0", n=2, robot=robot)
    try:
        obs, info = venv.reset(seed=0)
        assert np.all(info["position_error"] < 1e-9)
        obs, *_ = venv.step(np.zeros((2, 6)))
        assert venv.observation_space.contains(obs)
    finally:
        venv.close()


def test_render_gives_a_frame_per_env():
    venv = make_vec(n=2, render_mode="rgb_array", render_size=(96, 72), randomize=True)
    try:
        venv.reset(seed=0)
        frames = venv.render()
        assert isinstance(frames, tuple) and len(frames) == 2
        for frame in frames:
            assert frame.shape == (72, 96, 3) and frame.dtype == np.uint8 and frame.std() > 0
        assert not np.array_equal(frames[0], frames[1])  # two random references: two different scenes
    finally:
        venv.close()
        venv.close()


# ---------------------------------------------------------------------------------------------------- SB3


def test_sb3_adapter_episode_infos():
    from ur3_gym.env.sb3_vec_env import make_sb3_vec_env

    vec = make_sb3_vec_env("UR3LineTracking-v0", 3, seed=1, stagger=False, duration=0.2)
    try:
        obs = vec.reset()
        last = obs
        total = np.zeros(3)
        for _ in range(5):
            vec.step_async(np.zeros((3, 6), dtype=np.float32))
            obs, rewards, dones, infos = vec.step_wait()
            total += rewards
            if not dones.any():
                last = obs
        assert dones.all()
        for i, info in enumerate(infos):
            assert info["TimeLimit.truncated"] is True
            assert info["episode"]["l"] == 5
            assert info["episode"]["r"] == pytest.approx(total[i], rel=1e-6)
            assert info["terminal_observation"][obs_slice("phase")][0] == 1.0
            assert "position_error" in info
        # The adapter's reset seeded env i with 1 + i: the same start as a single env seeded so.
        single = gym.make("UR3LineTracking-v0", sim="kinematic", duration=0.2)
        # float32 entries near 0 carry rounding of their float64 sources (the single env's math.sin, the batch's
        # numpy sine), where ulps of a value next to 0 mean nothing: a relative float32 rounding, an absolute floor.
        np.testing.assert_allclose(single.reset(seed=2)[0], vec.reset()[1], rtol=1.2e-7, atol=1e-12)
        single.close()
        assert last.shape == (3, 39)
    finally:
        vec.close()


def _fixed_reference_rms(model, **env_kwargs) -> float:
    """RMS position error (m) of ``model``'s deterministic actions over one episode of the fixed circle."""
    env = gym.make("UR3CircleTracking-v0", sim="kinematic", **env_kwargs)
    try:
        obs, info = env.reset(seed=0)
        errors, done = [info["position_error"]], False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            errors.append(info["position_error"])
            done = terminated or truncated
    finally:
        env.close()
    return float(np.sqrt(np.mean(np.square(errors))))


def test_sb3_ppo_learns_on_the_native_vector_env():
    from stable_baselines3 import PPO

    from ur3_gym.env.sb3_vec_env import make_sb3_vec_env

    # A short but real PPO run (30 k steps, ~3 s) on 64 native envs of the fixed circle, 1 s episodes.
    vec = make_sb3_vec_env("UR3CircleTracking-v0", 64, seed=0, duration=1.0)
    try:
        model = PPO("MlpPolicy", vec, n_steps=16, batch_size=256, n_epochs=4, learning_rate=1e-3, gamma=0.95,
                    seed=0, device="cpu", policy_kwargs={"net_arch": [64, 64], "log_std_init": -1.0})  # fmt: skip
        untrained = _fixed_reference_rms(model, duration=1.0)  # ~85 mm: the arm barely moves
        model.learn(30_000)
        trained = _fixed_reference_rms(model, duration=1.0)
    finally:
        vec.close()
    assert model.num_timesteps == 30_720  # whole rollouts of 16 steps x 64 envs
    assert len(model.ep_info_buffer) > 0  # Monitor-style episode statistics reached SB3's logger
    # The evaluation error on the fixed reference falls: seeds 0..7 give 0.43..0.55 of the untrained error.
    assert trained < 0.7 * untrained, (untrained, trained)


def test_first_episode_steps_staggers_the_envs():
    venv = make_vec(n=3, duration=0.4)  # 10 steps an episode
    try:
        venv.reset(seed=0, options={"first_episode_steps": np.array([2, 5, 50])})
        ends = {i: [] for i in range(3)}
        for k in range(1, 26):
            _, _, _, truncated, _ = venv.step(np.zeros((3, 6)))
            for i in np.flatnonzero(truncated):
                ends[int(i)].append(k)
        # First episodes cut after 2 and 5 steps (50 is beyond the 10-step episode); then full episodes of 10
        # steps, each after the autoreset step of NEXT_STEP mode.
        assert ends == {0: [2, 13, 24], 1: [5, 16], 2: [10, 21]}
        with pytest.raises(ValueError, match="first_episode_steps"):
            venv.reset(options={"first_episode_steps": np.array([0, 1, 1])})
    finally:
        venv.close()


def test_sb3_adapter_staggers_first_episodes_reproducibly():
    from ur3_gym.env.sb3_vec_env import make_sb3_vec_env

    lengths = []
    for _ in range(2):
        vec = make_sb3_vec_env("UR3LineTracking-v0", 8, seed=3, duration=0.4)
        vec.reset()
        ended = np.zeros(8, dtype=int)
        for k in range(1, 11):
            vec.step_async(np.zeros((8, 6), dtype=np.float32))
            _, _, dones, infos = vec.step_wait()
            ended[dones & (ended == 0)] = k
            assert all(info["TimeLimit.truncated"] for info, d in zip(infos, dones, strict=True) if d)
        lengths.append(ended)
        vec.close()
    np.testing.assert_array_equal(lengths[0], lengths[1])  # seeded
    assert len(set(lengths[0].tolist())) > 2  # out of phase
    assert lengths[0].min() >= 1 and lengths[0].max() <= 10


def test_user_references_grow_the_tables_of_a_fixed_reference_batch():
    # Per-env user references in a fixed-reference batch, twice: the second grows tables that already hold
    # several slots, longer than the fixed reference's.
    venv = make_vec(n=3, duration=0.4)  # 10 steps
    single = gym.make("UR3LineTracking-v0", sim="kinematic", duration=1.0)
    try:
        single.reset(seed=0)
        poses = np.stack([single.step(np.zeros(6, dtype=np.float32))[4]["desired_pose"] for _ in range(20)])
        venv.reset(seed=0, options={"reference": [poses[:6], None, poses[:8]]})
        obs, _ = venv.reset(options={"reference": [None, poses, poses[:15]]})
        np.testing.assert_allclose(obs[1, obs_slice("desired_position")], poses[1, :3, 3], atol=1e-6)
        np.testing.assert_allclose(obs[2, obs_slice("desired_position")], poses[1, :3, 3], atol=1e-6)
        ends = np.zeros(3, dtype=int)
        for k in range(1, 20):
            _, _, _, truncated, info = venv.step(np.zeros((3, 6)))
            ends[truncated & (ends == 0)] = k
        assert ends.tolist() == [10, 19, 14]
    finally:
        venv.close()
        single.close()


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"control_freq": -1.0}, "control_freq"),
        ({"orientation_weight": -0.1}, "orientation_weight"),
        ({"init_noise": float("nan")}, "init_noise"),
        ({"timing": "cubic"}, "timing"),
        ({"render_mode": "human"}, "render_mode"),
        ({"robot": "ur99"}, "robot"),
        ({"duration": 1e9}, "duration"),
    ],
)
def test_bad_arguments_raise_as_in_the_single_env(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_vec(n=2, **kwargs)


# ------------------------------------------------------------------------------------------ batched resets


def _table_of(venv, i):
    """Sub-env i's tabulated reference this episode: desired positions, quaternions and twists."""
    core = venv.unwrapped.core
    s, n = core.slot[i], core.n_steps[i]
    return core.bank.p[s, : n + 1].copy(), core.bank.Q[s, : n + 1].copy(), core.bank.twist[s, : n + 1].copy()


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
@pytest.mark.parametrize("env_id", ur3_gym.ENV_IDS)
def test_batched_resets_give_each_sub_env_the_single_envs_references(env_id, mode):
    """Over many autoresets, in batches of every size, sub-env i's references are the single env's, seeded s + i.

    The envs' first episodes are staggered, so that the envs reset in batches of one to several and in other
    company each time; their generators also draw the start perturbation and the realism terms after each
    reference, so a batch that drew in another order than a reset alone would shift every later reference.
    The single env's k-th reference comes from resetting it k times: nothing is drawn between resets.
    """
    kwargs = {"randomize": True, "init_noise": 0.02, "duration": 0.4, "realism": {"joint_noise_std": 1e-3}}
    n, seed = 6, 40
    venv = make_vec(env_id, n=n, autoreset_mode=mode, **kwargs)
    tables = {i: [] for i in range(n)}
    try:
        venv.reset(seed=seed, options={"first_episode_steps": np.array([2, 2, 2, 5, 5, 9])})
        for i in range(n):
            tables[i].append(_table_of(venv, i))
        batch_sizes = set()
        for _ in range(45):
            steps = venv.unwrapped.core.k.copy()
            _, _, terminated, truncated, _ = venv.step(np.zeros((n, 6)))
            fresh = np.flatnonzero(venv.unwrapped.core.k < steps + 1)  # reset this step: the clock went back
            batch_sizes.add(len(fresh))
            for i in fresh:
                tables[int(i)].append(_table_of(venv, int(i)))
    finally:
        venv.close()
    assert {1, 2, 3} <= batch_sizes  # resets alone and in batches
    for i in range(n):
        single = gym.make(env_id, sim="kinematic", **kwargs)
        single.reset(seed=seed + i)
        assert len(tables[i]) >= 4
        for k, (p, Q, twist) in enumerate(tables[i]):
            if k:
                single.reset()
            table = single.unwrapped.table
            for got, expected in ((p, table.p), (Q, table.Q), (twist, table.twist)):
                np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
        single.close()
        # Different episodes, different references: a batch that reused a table would not pass the above by luck.
        assert not np.allclose(tables[i][0][0], tables[i][1][0])


def test_a_batch_with_a_bad_user_reference_leaves_every_env_as_it_was():
    venv = make_vec(n=3, randomize=True, duration=0.4)
    try:
        venv.reset(seed=0)
        for _ in range(3):
            venv.step(np.zeros((3, 6)))
        core = venv.unwrapped.core
        before = (core.q.copy(), core.k.copy(), core.bank.p.copy(), [r for r in core.references])
        state = [venv.unwrapped._rngs[i].bit_generator.state for i in range(3)]
        bad = np.tile(np.eye(4), (5, 1, 1))  # the base frame: below the floor margin
        with pytest.raises(ValueError, match="reference"):
            venv.reset(options={"reference": [None, bad, None]})
        np.testing.assert_array_equal(core.q, before[0])
        np.testing.assert_array_equal(core.k, before[1])
        np.testing.assert_array_equal(core.bank.p, before[2])
        assert core.references == before[3]
        assert [venv.unwrapped._rngs[i].bit_generator.state for i in range(3)] == state  # nothing drawn
    finally:
        venv.close()


# ---------------------------------------------------------------------------------------------- info, autoreset


def _layout(info: dict) -> dict:
    return {key: (np.asarray(value).shape, np.asarray(value).dtype) for key, value in info.items()}


def test_single_env_info_has_the_same_keys_shapes_and_dtypes_every_step():
    # The PyBullet episode drives the forearm onto the base: the terminating step of a self-collision has the
    # same keys as the others (the link names are on the core, not in info).
    for sim, action in (("kinematic", None), ("pybullet", np.array([0, 0.3, 1.0, 0, 0, 0], dtype=np.float32))):
        env = gym.make("UR3LineTracking-v0", sim=sim, duration=0.8 if sim == "kinematic" else None)
        try:
            _, info = env.reset(seed=0)
            assert tuple(info) == INFO_KEYS
            first = _layout(info)
            for value in info.values():
                assert hasattr(value, "dtype")  # torchrl's info reader reads .dtype: no Python scalars
            rng = np.random.default_rng(0)
            for _ in range(200):
                a = rng.uniform(-1, 1, 6).astype(np.float32) if action is None else action
                _, _, terminated, truncated, info = env.step(a)
                assert _layout(info) == first
                assert type(terminated) is bool and type(truncated) is bool
                if terminated or truncated:
                    break
            assert terminated or truncated
            if sim == "pybullet":
                assert terminated and info["self_collision"] >= 1
                assert ("base_link", "forearm_link") in env.unwrapped.core.contact_pairs
        finally:
            env.close()


@pytest.mark.parametrize("randomize", [False, True])
def test_native_info_matches_gymnasiums_sync_and_async_vector_envs(randomize):
    kwargs = {"sim": "kinematic", "randomize": randomize, "duration": 0.4}
    layouts = {}
    for mode in ("vector_entry_point", "sync", "async"):
        venv = gym.make_vec("UR3CircleTracking-v0", num_envs=2, vectorization_mode=mode, **kwargs)
        try:
            _, reset_info = venv.reset(seed=3)
            _, _, _, _, info = venv.step(np.full((2, 6), 0.1, dtype=np.float32))
            assert _layout(reset_info) == _layout(info)
            layouts[mode] = _layout(info)
            if mode == "vector_entry_point":
                native = info
        finally:
            venv.close()
    assert layouts["vector_entry_point"] == layouts["sync"] == layouts["async"]
    assert set(native) == set(INFO_KEYS) | {f"_{key}" for key in INFO_KEYS}
    for key in INFO_KEYS:  # the same dtypes as a batch of single envs: nothing batched as objects
        assert native[key].dtype != object and native[key].shape[0] == 2
    # Every mask is its own array: editing one leaves the others.
    masks = [native[f"_{key}"] for key in INFO_KEYS]
    assert len({id(m) for m in masks}) == len(masks)
    native["_time"][0] = False
    assert all(native[f"_{key}"].all() for key in INFO_KEYS if key != "time")


def test_reset_mask_sets_the_info_masks_of_the_reset_envs():
    venv = make_vec(n=3)
    try:
        venv.reset(seed=0)
        venv.step(np.zeros((3, 6)))
        mask = np.array([False, True, False])
        _, info = venv.reset(options={"reset_mask": mask})
        for key in INFO_KEYS:
            np.testing.assert_array_equal(info[f"_{key}"], mask)
        np.testing.assert_allclose(info["time"], [0.04, 0.0, 0.04])
    finally:
        venv.close()


def test_random_reference_tables_stay_within_41_7_kb_an_env_at_4096_envs():
    # 4096 envs with random references (the 16 s line, 401 instants) hold 41.7 kB of tables
    # each: 13 float64 an instant (position, quaternion, twist), the fixed reference's slot shared.
    venv = make_vec(n=4096, randomize=True)
    try:
        venv.reset(seed=0)
        venv.step(np.zeros((4096, 6)))
        assert venv.unwrapped.table_bytes / 4096 == pytest.approx(401 * 13 * 8 * 4097 / 4096)  # 41,714 B
    finally:
        venv.close()


def test_disabled_autoreset_waits_for_reset_mask():
    venv = make_vec(n=2, duration=0.2, autoreset_mode=AutoresetMode.DISABLED)  # 5 steps an episode
    try:
        assert venv.metadata["autoreset_mode"] == AutoresetMode.DISABLED
        venv.reset(seed=0, options={"first_episode_steps": np.array([2, 5])})
        for _ in range(2):
            _, _, _, truncated, info = venv.step(np.zeros((2, 6)))
        assert truncated.tolist() == [True, False] and "final_obs" not in info
        with pytest.raises(RuntimeError, match=r"envs \[0\] ended and autoreset_mode is DISABLED"):
            venv.step(np.zeros((2, 6)))
        obs, info = venv.reset(options={"reset_mask": np.array([True, False])})
        assert obs[0, obs_slice("phase")][0] == 0.0 and info["time"].tolist() == [0.0, pytest.approx(0.08)]
        _, reward, _, truncated, info = venv.step(np.zeros((2, 6)))
        # Env 0 started its new episode (no dummy step: its first step is a real one), env 1 went on.
        assert info["time"].tolist() == [pytest.approx(0.04), pytest.approx(0.12)] and (reward < 0).all()
    finally:
        venv.close()


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_every_autoreset_mode_is_accepted_by_name_and_value(mode):
    for value in (mode, mode.value):
        venv = make_vec(n=2, autoreset_mode=value)
        assert venv.autoreset_mode == mode and venv.metadata["autoreset_mode"] == mode
        venv.close()
