"""Third-party clients drive the envs: Gymnasium's vector RecordVideo, torchrl, skrl, Minari and tianshou.

The libraries come with the ``clients`` extra (``pip install -e ".[clients]"``, which CI installs). Without it a
test is skipped, except under CI (``CI`` set), where a missing library is a failure: a green CI then means that
every client ran.
"""

import importlib
import os

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import ur3_gym  # noqa: F401
from ur3_gym.env.core import INFO_KEYS
from ur3_gym.env.observation import obs_slice
from ur3_gym.sim import BACKENDS, SIMS

ENV_ID = "UR3LineTracking-v0"
STEPS = 10  # a 0.4 s episode at 25 Hz
FOLD = np.array([0, 0.3, 1.0, 0, 0, 0], dtype=np.float32)  # drives the forearm onto the base (with dynamics)


def _require(module: str):
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):  # CI installs the extra: missing is a failure
        return importlib.import_module(module)
    return pytest.importorskip(module, reason='the clients extra: pip install -e ".[clients]"')


def make_native(n: int, **kwargs):
    return gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", sim="kinematic", duration=0.4,
                        **kwargs)


# ------------------------------------------------------------------------------------------ Gymnasium RecordVideo


def test_vector_record_video_on_the_native_env(tmp_path):
    _require("moviepy")
    imageio_ffmpeg = _require("imageio_ffmpeg")
    from gymnasium.wrappers.vector import RecordVideo

    # 15 steps (16 frames): moviepy 2.2 drops the last frame of a clip whose n * (1 / fps) sums to less than
    # n / fps (Zulko/moviepy#2507: 11 to 14 frames at 25 fps), which is none of ours.
    steps = 15
    venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", sim="kinematic",
                        duration=steps / 25, render_mode="rgb_array", render_size=(64, 48))
    folder = tmp_path / "videos"  # a new folder: RecordVideo warns when it writes into an existing one
    venv = RecordVideo(venv, str(folder), episode_trigger=lambda episode: episode == 0, disable_logger=True)
    try:
        venv.reset(seed=0)
        for _ in range(steps + 2):  # the first episode, then the autoreset step that starts episode 1
            venv.step(np.zeros((2, 6), dtype=np.float32))
    finally:
        venv.close()
    video = folder / "rl-video-episode-0.mp4"
    assert video.is_file()
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(video))
    assert frames == steps + 1  # the reset frame and one per step
    reader = imageio_ffmpeg.read_frames(str(video))
    meta = next(reader)
    reader.close()
    assert tuple(meta["size"]) == (128, 48)  # the two envs' frames side by side


# ---------------------------------------------------------------------------------------------------- torchrl


@pytest.mark.parametrize("sim", SIMS)
def test_torchrl_check_env_specs_on_the_single_env_with_its_infos(sim):
    torch = _require("torch")
    _require("torchrl")
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import check_env_specs

    env = GymWrapper(gym.make(ENV_ID, sim=sim, duration=0.4))
    env.auto_register_info_dict()  # reads every info key: each needs a dtype and a fixed shape
    check_env_specs(env, seed=0)
    td = env.rollout(STEPS + 5)
    assert td.batch_size == (STEPS,) and td["next", "truncated"][-1].item()
    assert td["next", "desired_pose"].shape == (STEPS, 4, 4) and td["next", "q"].shape == (STEPS, 6)
    assert td["next", "is_success"].dtype == torch.bool and td["next", "self_collision"].dtype == torch.int64
    assert torch.isfinite(td["next", "position_error"]).all()
    env.close()


@pytest.mark.parametrize("mode", [AutoresetMode.DISABLED, AutoresetMode.SAME_STEP])
def test_torchrl_on_the_native_vector_env(mode):
    torch = _require("torch")
    _require("torchrl")
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import check_env_specs

    env = GymWrapper(make_native(3, autoreset_mode=mode))
    if mode == AutoresetMode.DISABLED:
        env.auto_register_info_dict()  # torchrl reads no info of a DISABLED env unless asked
    check_env_specs(env, seed=0)
    td = env.rollout(2 * STEPS + 5, break_when_any_done=False)
    assert td.batch_size == (3, 2 * STEPS + 5)
    done = td["next", "done"].squeeze(-1)
    assert done.sum().item() == 3 * 2 and done[:, STEPS - 1].all() and done[:, 2 * STEPS - 1].all()
    # Each episode's last step holds its own last observation and time; torchrl then starts the next one.
    phase = obs_slice("phase").start
    assert (td["next", "observation"][:, STEPS - 1, phase] == 1.0).all()
    assert (td["observation"][:, STEPS, phase] == 0.0).all()
    np.testing.assert_allclose(td["next", "time"][:, STEPS - 1].numpy(), 0.4)
    np.testing.assert_allclose(td["next", "time"][:, STEPS].numpy(), 0.04)
    assert torch.isfinite(td["next", "reward"]).all() and (td["next", "reward"] < 0).all()
    env.close()


def test_torchrl_refuses_next_step_autoreset():
    _require("torchrl")
    from torchrl.envs import GymWrapper

    venv = make_native(2)
    with pytest.raises(RuntimeError, match="SAME_STEP or DISABLED"):
        GymWrapper(venv)
    venv.close()


# ------------------------------------------------------------------------------------------------------- skrl


def test_skrl_wrapper_on_the_single_and_the_native_env():
    torch = _require("torch")
    _require("skrl")
    from skrl.envs.wrappers.torch import wrap_env

    single = wrap_env(gym.make(ENV_ID, sim="kinematic", duration=0.4), wrapper="gymnasium")
    obs, _ = single.reset()
    assert single.num_envs == 1 and obs.shape == (1, 39)
    obs, reward, terminated, truncated, _ = single.step(torch.zeros(1, 6))
    assert obs.shape == (1, 39) and reward.shape == terminated.shape == truncated.shape == (1, 1)
    single.close()

    env = wrap_env(make_native(4, autoreset_mode=AutoresetMode.SAME_STEP), wrapper="gymnasium")
    assert env.num_envs == 4 and env.observation_space.shape == (39,) and env.action_space.shape == (6,)
    obs, info = env.reset()
    assert obs.shape == (4, 39) and info["desired_pose"].shape == (4, 4, 4)
    for _ in range(STEPS):
        obs, reward, terminated, truncated, info = env.step(torch.zeros(4, 6))
    # skrl resets a vector env once and stores every step: in SAME_STEP mode the step that ends an episode
    # is a real transition and the observation is already the next episode's first.
    assert truncated.all() and (obs[:, obs_slice("phase")] == 0.0).all() and (reward < 0).all()
    env.close()


def test_skrl_next_step_autoreset_would_store_a_dummy_transition():
    # Why the README says SAME_STEP for skrl: with NEXT_STEP the step after an episode's end ignores the
    # action, returns reward 0 and is not done, and skrl's agents record it as a real transition.
    torch = _require("torch")
    _require("skrl")
    from skrl.envs.wrappers.torch import wrap_env

    env = wrap_env(make_native(2), wrapper="gymnasium")
    env.reset()
    for _ in range(STEPS):
        env.step(torch.full((2, 6), 0.5))
    _, reward, terminated, truncated, _ = env.step(torch.full((2, 6), 0.5))
    assert (reward == 0).all() and not (terminated | truncated).any()
    env.close()


def test_skrl_ppo_trains_on_real_transitions_only(tmp_path):
    torch = _require("torch")
    _require("skrl")
    from skrl.agents.torch import ExperimentCfg
    from skrl.agents.torch.ppo import PPO, PPO_CFG
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.memories.torch import RandomMemory
    from skrl.models.torch import DeterministicMixin, GaussianMixin, Model
    from skrl.trainers.torch import SequentialTrainer
    from torch import nn

    class Policy(GaussianMixin, Model):
        def __init__(self, observation_space, action_space, device):
            Model.__init__(self, observation_space=observation_space, action_space=action_space, device=device)
            GaussianMixin.__init__(self, clip_actions=True)
            self.net = nn.Sequential(nn.Linear(self.num_observations, 32), nn.Tanh(), nn.Linear(32, self.num_actions))
            self.log_std = nn.Parameter(torch.full((self.num_actions,), -1.0))

        def compute(self, inputs, role=""):
            return self.net(inputs["observations"]), {"log_std": self.log_std}

    class Value(DeterministicMixin, Model):
        def __init__(self, observation_space, action_space, device):
            Model.__init__(self, observation_space=observation_space, action_space=action_space, device=device)
            DeterministicMixin.__init__(self)
            self.net = nn.Sequential(nn.Linear(self.num_observations, 32), nn.Tanh(), nn.Linear(32, 1))

        def compute(self, inputs, role=""):
            return self.net(inputs["observations"]), {}

    torch.manual_seed(0)
    env = wrap_env(make_native(8, autoreset_mode=AutoresetMode.SAME_STEP), wrapper="gymnasium")
    rollouts = 16
    memory = RandomMemory(memory_size=rollouts, num_envs=env.num_envs, device="cpu")
    spaces = {"observation_space": env.observation_space, "action_space": env.action_space, "device": "cpu"}
    agent = PPO(models={"policy": Policy(**spaces), "value": Value(**spaces)}, memory=memory,
                cfg=PPO_CFG(rollouts=rollouts, learning_epochs=2, mini_batches=2,
                            experiment=ExperimentCfg(directory=str(tmp_path))), **spaces)  # not ./runs
    before = [p.detach().clone() for p in agent.policy.parameters()]
    # The test closes the env itself: skrl's default closes it again at exit, after pytest closed the log stream.
    cfg = {"timesteps": 4 * rollouts, "headless": True, "disable_progressbar": True, "close_environment_at_exit": False}
    SequentialTrainer(env=env, agents=agent, cfg=cfg).train()  # 8 envs x 64 steps
    for name in ("observations", "actions", "rewards", "values", "log_prob", "returns", "advantages"):
        assert torch.isfinite(memory.get_tensor_by_name(name)).all(), name
    rewards = memory.get_tensor_by_name("rewards")
    assert rewards.shape == (rollouts, 8, 1) and (rewards < 0).all()  # no zero-reward dummy transition
    assert memory.get_tensor_by_name("truncated").any()  # the rollout crossed episode ends
    assert any(not torch.equal(a, b.detach()) for a, b in zip(before, agent.policy.parameters(), strict=True))
    env.close()


# ----------------------------------------------------------------------------------------------------- Minari


def _collect(minari, sim: str, episodes: int, policy) -> tuple:
    """Episodes of the single env through Minari's DataCollector with every info; a dataset of them."""
    collector = minari.DataCollector(gym.make(ENV_ID, sim=sim), record_infos=True)
    lengths = []
    try:
        for episode in range(episodes):
            collector.reset(seed=episode)
            k, done = 0, False
            while not done:
                _, _, terminated, truncated, _ = collector.step(policy())
                k, done = k + 1, terminated or truncated
            lengths.append(k)
        dataset = collector.create_dataset(
            dataset_id=f"ur3_gym/line-{sim}-v0", algorithm_name="random", description=f"{sim} test episodes",
            code_permalink="https://example.invalid/ur3_gym", author="tests", author_email="tests@example.invalid",
        )
    finally:
        collector.close()
    return dataset, lengths


@pytest.mark.filterwarnings("ignore:`eval_env` is set to None")
def test_minari_dataset_records_and_loads_the_infos(tmp_path, monkeypatch):
    minari = _require("minari")
    _require("jax")  # minari[create]: DataCollector's episode buffers
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    rng = np.random.default_rng(0)
    # Kinematic episodes of random actions, and on each backend with dynamics one that ends in a self-collision:
    # every step's infos, the terminating contact's included, must have the keys and shapes of the reset's (Minari
    # refuses any other).
    colliding = [sim for sim in SIMS if BACKENDS[sim].dynamics]
    runs = [_collect(minari, "kinematic", 2, lambda: rng.uniform(-0.3, 0.3, 6).astype(np.float32))]
    runs += [_collect(minari, sim, 1, lambda: FOLD) for sim in colliding]
    for dataset, lengths in runs:
        loaded = minari.load_dataset(dataset.spec.dataset_id)
        assert loaded.total_episodes == len(lengths) and loaded.total_steps == sum(lengths)
        for episode, n in zip(loaded.iterate_episodes(), lengths, strict=True):
            infos = episode.infos
            assert set(infos) == set(INFO_KEYS)
            assert infos["time"].shape == infos["is_success"].shape == (n + 1,)  # the reset and every step
            assert infos["q"].shape == (n + 1, 6) and infos["desired_pose"].shape == (n + 1, 4, 4)
            assert infos["is_success"].dtype == bool and infos["self_collision"].dtype == np.int64
            assert np.isfinite(infos["position_error"]).all()
    for sim in colliding:
        contact = next(minari.load_dataset(f"ur3_gym/line-{sim}-v0").iterate_episodes())
        assert contact.terminations[-1] and contact.infos["self_collision"][-1] >= 1, sim


# --------------------------------------------------------------------------------------------------- tianshou


@pytest.mark.parametrize("sim", SIMS)
def test_tianshou_buffer_stores_every_info_key(sim):
    _require("tianshou")
    from tianshou.algorithm.algorithm_base import RandomActionPolicy
    from tianshou.data import Collector, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv

    # tianshou steps and resets its own vector envs of single envs, one env id at a time.
    venv = DummyVectorEnv([lambda: gym.make(ENV_ID, sim=sim, duration=0.4) for _ in range(2)])
    buffer = VectorReplayBuffer(100, 2)
    collector = Collector(RandomActionPolicy(venv.action_space[0]), venv, buffer)
    collector.reset()
    stats = collector.collect(n_step=4 * STEPS, random=True)
    assert stats.n_collected_steps == 4 * STEPS and stats.n_collected_episodes == 4
    batch, _ = buffer.sample(0)
    assert set(INFO_KEYS) <= set(batch.info.keys())
    assert batch.info["desired_pose"].shape == (4 * STEPS, 4, 4) and batch.info["is_success"].dtype == bool
    venv.close()
