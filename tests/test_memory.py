"""Memory for the RL agents: the last steps of inputs and the agent's last actions (``PolicyIO.history``,
``command_history``), in training (``FeatureVecEnv``) and when scored (``TrainedPolicy``), checked against the
inputs stacked by hand from the raw observations."""

import numpy as np
import pytest
import yaml
from stable_baselines3 import PPO

from ur3_gym.env.observation import training_scale
from ur3_gym.policies.io import History, PolicyIO, TrainedPolicy
from ur3_gym.training import TrainConfig, TrainingWrappers, make_training_vec_env, train

ENV = "UR3LineTracking-v0"
SHORT = {"sim": "kinematic", "duration": 0.2}  # 5 control steps: episodes end within the test


def test_policy_io_saves_its_memory_and_reads_older_models_as_without():
    io = PolicyIO(history=3, command_history=2)
    assert io.feature_size == 3 * 39 + 2 * 6 and io.memory and io.stateful and io.wraps and io.transforms
    assert PolicyIO.from_dict(io.as_dict()) == io
    old = {"preview_steps": 0, "features": [], "action_scale": None, "control_period": 0.04}  # saved before memory
    assert PolicyIO.from_dict(old) == PolicyIO() and not PolicyIO().memory
    for bad, message in (({"history": 0}, "history: expected an integer >= 1, got 0"),
                         ({"command_history": -1}, "command_history: expected an integer >= 0, got -1"),
                         ({"history": 2.5}, "history: expected an integer >= 1, got 2.5")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            PolicyIO(**bad)


def test_history_stacks_rows_forgets_at_a_start_and_peeks_without_pushing():
    h = History(2, 1, width=3)
    a, b, c = np.ones((2, 3)), 2 * np.ones((2, 3)), 3 * np.ones((2, 3))
    np.testing.assert_array_equal(h.push(a), np.hstack([a, a, np.zeros((2, 6))]))
    h.record(np.full((2, 6), 0.5))
    np.testing.assert_array_equal(h.push(b, np.array([False, True])),
                                  [[1, 1, 1, 2, 2, 2, *[0.5] * 6], [2, 2, 2, 2, 2, 2, *[0] * 6]])  # fmt: skip
    h.record(np.full((2, 6), 7.0))  # clipped to the action space
    np.testing.assert_array_equal(h.peek(0, c[0]), [2, 2, 2, 3, 3, 3, *[1.0] * 6])
    np.testing.assert_array_equal(h.memory()[0], [1, 1, 1, 2, 2, 2, *[1.0] * 6])  # peek pushed nothing


def test_training_envs_give_the_agent_its_past_inputs_and_actions():
    io = PolicyIO(history=2, command_history=1)
    raw = make_training_vec_env(ENV, 2, 5, SHORT, vec="dummy")
    mem = make_training_vec_env(ENV, 2, 5, SHORT, vec="dummy", wrappers=TrainingWrappers(io=io))
    assert mem.observation_space.shape == (2 * 39 + 6,)
    scale = training_scale(0).astype(np.float64)
    x_raw, x_mem = raw.reset(), mem.reset()
    scaled = lambda o: (np.asarray(o, dtype=np.float64) / scale).astype(np.float32)  # noqa: E731
    np.testing.assert_array_equal(x_mem, np.hstack([scaled(x_raw), scaled(x_raw), np.zeros((2, 6), np.float32)]))
    rng = np.random.default_rng(0)
    previous, last_action, ends = scaled(x_raw), None, 0
    for _ in range(8):
        action = rng.uniform(-1, 1, (2, 6)).astype(np.float32)
        o_raw, _, done_raw, info_raw = raw.step(action)
        o_mem, _, done_mem, info_mem = mem.step(action)
        np.testing.assert_array_equal(done_raw, done_mem)
        for i in range(2):
            if done_raw[i]:  # the terminal input: the ended episode's last input, its last step and action
                terminal = scaled(info_raw[i]["terminal_observation"][None])[0]
                np.testing.assert_array_equal(info_mem[i]["terminal_observation"],
                                              np.concatenate([previous[i], terminal, action[i]]))  # fmt: skip
                np.testing.assert_array_equal(o_mem[i], np.concatenate([scaled(o_raw[i : i + 1])[0]] * 2
                                                                       + [np.zeros(6, np.float32)]))  # fmt: skip
                ends += 1
            else:
                np.testing.assert_array_equal(o_mem[i], np.concatenate([previous[i], scaled(o_raw[i : i + 1])[0],
                                                                        action[i]]))  # fmt: skip
        previous, last_action = scaled(o_raw), action
    assert ends >= 2 and last_action is not None
    raw.close()
    mem.close()


def test_a_scored_agent_sees_what_it_trained_on(tmp_path):
    """``TrainedPolicy`` builds the inputs of training: a real PPO model's actions on inputs stacked by hand."""
    io = PolicyIO(history=2, command_history=2)
    venv = make_training_vec_env(ENV, 1, 0, SHORT, vec="dummy", wrappers=TrainingWrappers(io=io))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=16, seed=0, device="cpu")
    policy = TrainedPolicy(model, io)
    import gymnasium as gym

    env = gym.make(ENV, **SHORT)
    scale = training_scale(0).astype(np.float64)
    scaled = lambda o: (np.asarray(o, dtype=np.float64) / scale).astype(np.float32)  # noqa: E731
    obs0, _ = env.reset(seed=0)
    a0, _ = policy.predict(obs0, episode_start=np.array([True]))
    np.testing.assert_array_equal(a0, model.predict(np.concatenate([scaled(obs0)] * 2 + [np.zeros(12, np.float32)]),
                                                    deterministic=True)[0])  # fmt: skip
    obs1, *_ = env.step(a0)
    a1, _ = policy.predict(obs1, episode_start=np.array([False]))
    inputs = np.concatenate([scaled(obs0), scaled(obs1), np.zeros(6, np.float32), np.clip(a0, -1, 1)])
    np.testing.assert_array_equal(a1, model.predict(inputs, deterministic=True)[0])
    env.close()
    venv.close()


def test_train_saves_the_memory_with_the_model_and_the_evaluation_reads_it(tmp_path):
    from ur3_gym.evaluation import EvaluationConfig, evaluate
    from ur3_gym.policies.io import IO_ATTRIBUTE

    config = tmp_path / "hp.yaml"
    config.write_text(yaml.safe_dump({"default": {"ppo": {
        "n_steps": 64, "batch_size": 64, "n_epochs": 1, "n_envs": 1, "eval_freq": 64, "checkpoint_freq": 64,
        "policy_kwargs": {"net_arch": [16]}, "history": 2, "command_history": 1}}}))  # fmt: skip
    final = train(TrainConfig("ppo", ENV, tmp_path / "run", timesteps=64,
                              env_kwargs={"sim": "kinematic", "duration": 2.0}, config=config,
                              progress_bar=False))  # fmt: skip
    model = PPO.load(final, device="cpu")
    assert PolicyIO.from_dict(getattr(model, IO_ATTRIBUTE)) == PolicyIO(history=2, command_history=1)
    assert model.observation_space.shape == (2 * 39 + 6,)
    (record,) = evaluate(EvaluationConfig([ENV], [f"ppo:{final}"], sims=("kinematic",), suites=("test",), suite_size=2,
                                          env_kwargs={"duration": 2.0}, plots=False))  # fmt: skip
    assert record["episodes"] == 2
