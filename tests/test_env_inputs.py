"""Every input at every door: random kwargs, reset options and actions either work or raise a clear error.

Property-based (hypothesis): each draw mixes valid and invalid values of every option (strings for bools,
bools for numbers, negative sizes, unknown names, NaN actions, unknown reset keys). The env must either work
(finite observations and rewards, inside its spaces where the action is) or raise a ValueError or TypeError
whose message names the argument; nothing else may escape, and the process never aborts (a render of a bad
size used to abort it in C++).
"""

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ur3_gym  # noqa: F401
from ur3_gym.env.options import ENV_OPTIONS

ID = "UR3CircleTracking-v0"

VALUES = {
    "randomize": st.sampled_from([True, False, "false", "true", 1, 0, None, np.bool_(True)]),
    "control_freq": st.sampled_from([25.0, 50, 10.0, "fast", -1.0, 0.0, math.nan, math.inf, True, None]),
    "duration": st.sampled_from([None, 1.0, 2, -1.0, 0.0, "long", math.nan, 1e9]),
    "timing": st.sampled_from(["quintic", "linear", "trapezoidal", "cubic", 3, None]),
    "orientation_weight": st.sampled_from([0.1, 0.0, 1, -0.1, "w", math.inf]),
    "init_noise": st.sampled_from([0.0, 0.01, -0.01, "0", math.nan]),
    "robot": st.sampled_from(["ur3", "ur5e", "UR10", "ur4", 3, None]),
    "success_position_threshold": st.sampled_from([0.005, 0.01, -1.0, 0.0, "x", math.inf]),
    "success_orientation_threshold": st.sampled_from([0.1, -0.1, 0.0, None]),
    "render_size": st.sampled_from([(64, 48), (-5, 10), (0, 0), (10,), "640,480", (1e9, 10), (10.5, 10), (10, 20000)]),
    "render_mode": st.sampled_from([None, "rgb_array", "human", "video"]),
    "realism": st.sampled_from(["ideal", "typical", "typo", {"action_delay": 0.05}, {"action_delay": -1},
                                {"bogus": 1}, 3, "joint_noise_std=1e-3", "control=position"]),
    "physics_time_step": st.sampled_from([0.005, 0.01, 0.003, -0.005, "dt"]),
    "preview_steps": st.sampled_from([0, 2, -1, 100, 1.5, True, "3"]),
    "reference_distribution": st.sampled_from(["task", "near-singular", "singular", 3, None]),
    "bogus_argument": st.sampled_from([1]),
}
OPTION_NAMES = [o.name for o in ENV_OPTIONS if o.name != "sim"] + ["bogus_argument"]


def kwargs_strategy():
    return st.lists(st.sampled_from(OPTION_NAMES), unique=True, max_size=4).flatmap(
        lambda names: st.fixed_dictionaries({name: VALUES[name] for name in names})
    )


ACTIONS = st.sampled_from(["zeros", "ones", "big", "nan", "inf", "short", "list", "ints"])


def action_of(kind: str, n: int | None):
    shape = (6,) if n is None else (n, 6)
    return {
        "zeros": np.zeros(shape),
        "ones": np.ones(shape, dtype=np.float32),
        "big": np.full(shape, 3.0),
        "nan": np.full(shape, np.nan),
        "inf": np.full(shape, np.inf),
        "short": np.zeros(shape[:-1] + (5,)),
        "list": np.zeros(shape).tolist(),
        "ints": np.zeros(shape, dtype=np.int64),
    }[kind]


OPTIONS = st.sampled_from([None, {}, {"referenc": 1}, {"reference": "poses"}, {"reference": np.zeros((3, 4, 4))},
                           {"reference": None}, "options"])


def _named(err: Exception, kwargs: dict, options) -> bool:
    text = str(err)
    names = [*kwargs, "options", "reference", "action", "render_size", "physics_time_step", "duration", "realism",
             "render_mode", "unexpected keyword", "seed"]
    return any(name in text for name in names)


def _exercise(make, kwargs, options, actions, vector: bool):
    try:
        env = make(kwargs)
    except (ValueError, TypeError) as err:
        assert _named(err, kwargs, options), f"{type(err).__name__} names no argument: {err}"
        return
    try:
        try:
            obs, _ = env.reset(seed=0, options=options)
        except (ValueError, TypeError) as err:
            assert _named(err, kwargs, options), f"{type(err).__name__} names no argument: {err}"
            obs, _ = env.reset(seed=0)
        assert np.isfinite(obs).all()
        n = env.unwrapped.num_envs if vector else None
        for kind in actions:
            try:
                obs, reward, terminated, truncated, _ = env.step(action_of(kind, n))
            except (ValueError, TypeError) as err:
                assert "action" in str(err), f"{type(err).__name__} names no argument: {err}"
                continue
            assert np.isfinite(obs).all() and np.isfinite(reward).all()
            if np.any(terminated) or np.any(truncated):
                env.reset()
        if kwargs.get("render_mode") == "rgb_array":
            frame = env.render()
            frames = frame if vector else (frame,)
            for f in frames:
                assert f.shape == (*kwargs.get("render_size", (480, 360))[::-1], 3)
    finally:
        env.close()


SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)


@pytest.mark.parametrize("sim", ur3_gym.sim.SIMS)
@SETTINGS
@given(kwargs=kwargs_strategy(), options=OPTIONS, actions=st.lists(ACTIONS, max_size=4))
def test_single_env_inputs_work_or_raise_a_named_error(sim, kwargs, options, actions):
    kwargs = {k: v for k, v in kwargs.items() if not (sim == "pybullet" and k == "render_mode" and v == "human")}
    # Gymnasium's passive checker cannot take a first reset that raises (it then fails on the first step with
    # "cannot unpack non-iterable NoneType", an upstream bug): these inputs meet the env itself.
    _exercise(lambda kw: gym.make(ID, sim=sim, disable_env_checker=True, **kw), kwargs, options, actions,
              vector=False)


@SETTINGS
@given(kwargs=kwargs_strategy(), options=OPTIONS, actions=st.lists(ACTIONS, max_size=4))
def test_vector_env_inputs_work_or_raise_a_named_error(kwargs, options, actions):
    kwargs = {k: v for k, v in kwargs.items() if k != "physics_time_step"}

    def make(kw):
        return gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point", sim="kinematic", **kw)

    _exercise(make, kwargs, options, actions, vector=True)


def test_bool_options_refuse_strings():
    with pytest.raises(TypeError, match="randomize: expected a bool"):
        gym.make(ID, sim="kinematic", randomize="false")


@pytest.mark.parametrize("size", [(-5, 10), (0, 0), (10, 100000)])
def test_render_size_is_bounded(size):
    with pytest.raises(ValueError, match="render_size"):
        gym.make(ID, sim="kinematic", render_mode="rgb_array", render_size=size)


def test_unknown_reset_options_are_refused_with_close_matches():
    env = gym.make(ID, sim="kinematic")
    with pytest.raises(ValueError, match="Did you mean reference"):
        env.reset(options={"referenc": None})
    env.close()
    venv = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point", sim="kinematic")
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_msk": np.ones(2, dtype=bool)})
    venv.close()


def test_env_config_is_generated_from_the_option_table():
    import dataclasses

    from ur3_gym.env.options import EnvConfig
    from ur3_gym.robots import RobotSpec

    fields = dataclasses.fields(EnvConfig)
    assert [f.name for f in fields] == [o.name for o in ENV_OPTIONS]  # one row, one field, in the table's order
    defaults = EnvConfig()
    for option in ENV_OPTIONS:  # each field's default is its row's, checked
        assert getattr(defaults, option.name) == option.check(option.name, option.default), option.name
    assert isinstance(defaults.robot, RobotSpec) and dict(zip([f.name for f in fields], [f.type for f in fields],
                                                              strict=True))["robot"] is RobotSpec  # fmt: skip
    with pytest.raises(dataclasses.FrozenInstanceError):
        defaults.sim = "kinematic"
    # The attributes an env shows are the rows marked so: sim, duration, physics_time_step and
    # reference_distribution stay in env.config only.
    env = gym.make(ID, sim="kinematic").unwrapped
    try:
        hidden = {o.name for o in ENV_OPTIONS if not o.attribute}
        assert hidden == {"sim", "duration", "physics_time_step", "reference_distribution"}
        for option in ENV_OPTIONS:
            if option.attribute:
                assert getattr(env, option.name) == getattr(env.config, option.name), option.name
        assert env.config.sim == "kinematic" and env.dt == 1.0 / env.config.control_freq
    finally:
        env.close()
