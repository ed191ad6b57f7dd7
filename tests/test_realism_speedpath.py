"""The realism step's fast paths against their general forms: the same numbers, to 1e-12.

References: the command pipeline as first written (one array form for every N, the FIFO sorted each period),
the library's checked rotations, ``kin.fk_tables``, and the single env against the native vector env of one.
"""

import math

import gymnasium as gym
import numpy as np
import pytest

import ur3_gym  # noqa: F401
from ur3_gym import kinematics as kin
from ur3_gym.env.core import _OBS_ORDER
from ur3_gym.env.core_kinematics import fk_each as _fk_each
from ur3_gym.env.observation import OBS_FIELDS
from ur3_gym.kinematics import rotations as rot
from ur3_gym.realism import CommandPipeline, OneEnvPipeline, Realism
from ur3_gym.realism.pipeline import _lag_piece
from ur3_gym.robots import get_robot

QD_MAX = get_robot("ur3").qd_max_array
DT = 0.04
TOL = {"rtol": 0.0, "atol": 1e-12}


class ReferencePipeline(CommandPipeline):
    """``CommandPipeline``'s period as first written: every piece the general lag, the FIFO sorted."""

    def send(self, actions, jitter):
        if self.position:
            self.target = self.target + actions * self.qd_max * self.dt
            command = self.target
        else:
            command = actions * self.qd_max
        delay = self.realism.action_delay + (0.0 if jitter is None else jitter)
        arrival = np.maximum(delay, self.last_arrival)
        self.last_arrival = np.broadcast_to(arrival, (self.n,)).copy()
        free = np.argmax(np.isinf(self.arrival), axis=1)
        rows = np.arange(self.n)
        self.pending[rows, free] = command
        self.arrival[rows, free] = arrival

    def _arrive(self, hit, command, at):
        if self.position:
            speed = np.clip((command - self.q) / self.dt, -self.qd_max, self.qd_max)
            self.active = np.where(hit[:, None], speed, self.active)
            self.until = np.where(hit, at + self.dt, self.until)
        else:
            self.active = np.where(hit[:, None], command, self.active)

    def _move(self, t0, t1):
        if self.position:
            mid = np.clip(self.until, t0, t1)
            dq, qd = _lag_piece(self.qd, self.active, (mid - t0)[:, None], self.tau, self.acc)
            self.q, self.qd = self.q + dq, qd
            ended = self.until <= t1
            self.active = np.where(ended[:, None], 0.0, self.active)
            self.until = np.where(ended, np.inf, self.until)
            t0 = mid
        dq, qd = _lag_piece(self.qd, self.active, (t1 - t0)[:, None], self.tau, self.acc)
        self.q, self.qd = self.q + dq, qd

    def advance(self, t_end):
        t_end_arr = np.full(self.n, t_end)
        t = self._t
        for m in range(self.slots):
            at = np.minimum(self.arrival[:, m], t_end_arr)
            hit = self.arrival[:, m] <= t_end_arr
            at = np.maximum(at, t)
            self._move(t, at)
            self._arrive(hit & np.isfinite(self.arrival[:, m]), self.pending[:, m], at)
            self.arrival[:, m] = np.where(hit, -np.inf, self.arrival[:, m])
            t = at
        self._move(t, t_end_arr)
        self._t = t_end_arr

    def end_period(self):
        consumed = self.arrival == -np.inf
        order = np.argsort(consumed, axis=1, kind="stable")
        self.arrival = np.take_along_axis(np.where(consumed, np.inf, self.arrival), order, axis=1) - self.dt
        self.pending = np.take_along_axis(self.pending, order[:, :, None], axis=1)
        self.last_arrival = self.last_arrival - self.dt
        self.until = self.until - self.dt


TERMS = {
    "typical": Realism(action_delay=0.008, action_delay_jitter=0.008, velocity_time_constant=0.03),
    "delay of 1.5 periods, jitter": Realism(action_delay=0.06, action_delay_jitter=0.03),
    "delay of a whole period": Realism(action_delay=DT),
    "lag and acceleration bound": Realism(action_delay=0.01, velocity_time_constant=0.03,
                                          max_joint_acceleration=5.0),
    "acceleration ramp": Realism(max_joint_acceleration=4.0),
    "position control": Realism(control="position", action_delay=0.01, velocity_time_constant=0.02),
    "position, jitter": Realism(control="position", action_delay_jitter=0.05),
}
STATE = ("pending", "arrival", "last_arrival", "q", "qd", "active", "until", "target")


def _run(pipes, realism, n, periods=60, substeps=1, seed=0):
    """Drive the pipelines with the same commands; compare their whole state after every period."""
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(-1, 1, (n, 6))
    for pipe in pipes:
        pipe.reset(np.arange(n), q0)
    for k in range(periods):
        actions = rng.uniform(-1, 1, (n, 6))
        if k % 9 == 3:
            actions[:, :2] = 0.0  # two joints commanded to stop
        jitter = rng.uniform(0, realism.action_delay_jitter, n) if realism.action_delay_jitter else None
        if k == 20:  # some envs start over mid-run (the vector env's autoreset)
            for pipe in pipes:
                pipe.reset(np.array([0]), q0[:1])
        for pipe in pipes:
            pipe.send(actions, jitter)
            pipe.begin_period()
            for s in range(substeps):  # PyBullet: once a physics step
                pipe.advance(min((s + 1) * DT / substeps, DT))
            pipe.end_period()
        states = [pipe.get_state() for pipe in pipes]
        for state in states[1:]:
            for key in STATE:
                np.testing.assert_allclose(state[key], states[0][key], err_msg=f"period {k}: {key}", **TOL)


@pytest.mark.parametrize("substeps", [1, 4])
@pytest.mark.parametrize("term", list(TERMS))
def test_pipeline_follows_its_first_form_for_a_batch_and_for_one_env(term, substeps):
    realism = TERMS[term]
    _run([ReferencePipeline(realism, 5, DT, QD_MAX), CommandPipeline(realism, 5, DT, QD_MAX)], realism, 5,
         substeps=substeps)
    _run([ReferencePipeline(realism, 1, DT, QD_MAX), CommandPipeline(realism, 1, DT, QD_MAX),
          OneEnvPipeline(realism, 1, DT, QD_MAX)], realism, 1, substeps=substeps, seed=1)


def test_a_command_queued_into_a_consumed_slot_is_sorted_as_before():
    """Out of the env's order (send after advance, before end_period): the FIFO's general sort still applies."""
    realism = TERMS["delay of 1.5 periods, jitter"]
    pipes = [ReferencePipeline(realism, 3, DT, QD_MAX), CommandPipeline(realism, 3, DT, QD_MAX),
             OneEnvPipeline(realism, 1, DT, QD_MAX)]
    rng = np.random.default_rng(5)
    for pipe in pipes:
        pipe.reset(np.arange(pipe.n), np.zeros((pipe.n, 6)))
    for k in range(6):
        actions, jitter = rng.uniform(-1, 1, (3, 6)), rng.uniform(0, 0.03, 3)
        for pipe in pipes:
            n = pipe.n
            pipe.send(actions[:n], jitter[:n])
            pipe.begin_period()
            pipe.advance(DT)
            if k % 2:
                pipe.send(actions[:n] * 0.5, jitter[:n])  # into the first consumed slot
            pipe.end_period()
        for key in STATE:
            np.testing.assert_allclose(pipes[1].get_state()[key], pipes[0].get_state()[key], **TOL)
            np.testing.assert_allclose(pipes[2].get_state()[key], pipes[0].get_state()[key][:1], **TOL)


def test_one_env_pipeline_state_round_trips_and_reads_as_arrays():
    realism = TERMS["typical"]
    pipe = OneEnvPipeline(realism, 1, DT, QD_MAX)
    pipe.reset(0, np.zeros(6))
    pipe.send(np.full((1, 6), 0.5), np.array([0.003]))
    assert pipe.arrival.shape == (1, pipe.slots) and pipe.pending.shape == (1, pipe.slots, 6)
    assert pipe.q.shape == (1, 6) and pipe.last_arrival.shape == (1,)
    state = pipe.get_state()
    other = OneEnvPipeline(realism, 1, DT, QD_MAX)
    other.set_state(state)
    for p in (pipe, other):
        p.begin_period()
        p.advance(DT)
        p.end_period()
    for key in STATE:
        np.testing.assert_array_equal(getattr(other, key), getattr(pipe, key))
    with pytest.raises(ValueError, match="one env"):
        OneEnvPipeline(realism, 2, DT, QD_MAX)


def _rotations(rng, n, spread):
    """n rotations near a random one (``spread`` rad), so that a batch shares Shepperd's candidate or not."""
    return kin.rotation_from_rotation_vector(rng.normal(size=3) * 2.0 + rng.normal(size=(n, 3)) * spread)


def test_unchecked_quaternions_and_errors_are_the_checked_ones():
    rng = np.random.default_rng(0)
    for spread in (1e-3, 0.3, 3.0):
        for n in (1, 7, 500):
            R = _rotations(rng, n, spread)
            np.testing.assert_allclose(rot.quaternion_from_rotation_unchecked(R), kin.quaternion_from_rotation(R),
                                       **TOL)
            Qd, Qe = kin.quaternion_from_rotation(R), kin.quaternion_from_rotation(_rotations(rng, n, spread))
            np.testing.assert_allclose(rot.quaternion_error_unchecked(Qd, Qe), kin.quaternion_error(Qd, Qe), **TOL)
    # Ties between Shepperd's candidates (half turns, quarter turns, the identity): argmax takes the first.
    R = np.round(kin.rotation_from_rotation_vector(np.array(
        [[0, 0, 0], [math.pi, 0, 0], [0, math.pi, 0], [0, 0, math.pi], [math.pi / 2, 0, 0], [0, 0, math.pi / 2]])))
    np.testing.assert_array_equal(rot.quaternion_from_rotation_unchecked(R), kin.quaternion_from_rotation(R))
    assert rot.quaternion_from_rotation_unchecked(np.zeros((0, 3, 3))).shape == (0, 4)


def test_blocked_fk_of_per_env_tables_is_fk_tables():
    rng = np.random.default_rng(1)
    n = 64
    q = rng.uniform(-3, 3, (n, 6))
    nominal = np.array([kin.UR3.d, kin.UR3.a, kin.UR3.alpha, kin.UR3.offset])
    d, a, alpha, offset = (np.tile(col, (n, 1)) + rng.normal(0, 1e-3, (n, 6)) for col in nominal)
    rows = tuple(np.repeat(x[:, None], 3, axis=1) for x in (a.T, d.T, np.cos(alpha.T), np.sin(alpha.T)))
    np.testing.assert_allclose(_fk_each(q, offset, rows), kin.fk_tables(q, d, a, alpha, offset), **TOL)


def test_the_one_env_observation_lists_the_fields_in_the_table_order():
    assert tuple(f.name for f in OBS_FIELDS) == _OBS_ORDER


REALISMS = {
    "typical": "typical",
    "typical, position control": {"preset": "typical", "control": "position"},
    "typical, no tracker": {"preset": "typical", "pose_sensor_noise": None},
    "encoder and calibration": {"encoder_resolution": 1e-3, "dh_error_std": (1e-3, 1e-3, 2e-3, 1e-3)},
    "lag and acceleration bound": {"velocity_time_constant": 0.03, "max_joint_acceleration": 5.0},
}


@pytest.mark.parametrize("randomize", [False, True])
@pytest.mark.parametrize("realism", list(REALISMS))
def test_single_env_float_path_is_the_vector_env_of_one(realism, randomize):
    """The single env (Python floats) and the vector env of one env (arrays): the same episodes."""
    kwargs = {"sim": "kinematic", "realism": REALISMS[realism], "randomize": randomize, "duration": 2.0}
    env = gym.make("UR3CircleTracking-v0", **kwargs)
    venv = gym.make_vec("UR3CircleTracking-v0", num_envs=1, vectorization_mode="vector_entry_point", **kwargs)
    try:
        obs, info = env.reset(seed=4)
        vobs, vinfo = venv.reset(seed=4)
        rng = np.random.default_rng(2)
        ended = False
        for k in range(120):  # two episodes and a half: the autoreset's fresh draws too
            np.testing.assert_allclose(vobs[0], obs, rtol=1e-6, atol=1e-7)
            for key in ("position_error", "orientation_error", "q", "actual_pose", "desired_pose"):
                np.testing.assert_allclose(vinfo[key][0], info[key], err_msg=f"step {k}: {key}", **TOL)
            action = np.clip(rng.normal(0, 0.2, 6), -1, 1)
            if ended:  # the vector env resets on the step after the end (NEXT_STEP), ignoring the action
                obs, info = env.reset()
                vobs, _, _, _, vinfo = venv.step(action[None])
                ended = False
                continue
            obs, reward, terminated, truncated, info = env.step(action)
            vobs, vreward, vterminated, vtruncated, vinfo = venv.step(action[None])
            np.testing.assert_allclose(vreward[0], reward, **TOL)
            assert (vterminated[0], vtruncated[0]) == (terminated, truncated)
            ended = terminated or truncated
        assert k == 119
    finally:
        env.close()
        venv.close()


def test_batch_true_tables_are_made_when_read_and_give_the_true_pose():
    venv = gym.make_vec("UR3LineTracking-v0", num_envs=4, vectorization_mode="vector_entry_point",
                        sim="kinematic", realism="typical")
    try:
        venv.reset(seed=0)
        _, _, _, _, info = venv.step(np.full((4, 6), 0.1))
        tables = venv.unwrapped.privileged()["dh"]
        assert len({t.d for t in tables}) == 4 and all(t != kin.UR3 for t in tables)
        for i, table in enumerate(tables):
            np.testing.assert_allclose(kin.fk(info["q"][i], table), info["actual_pose"][i], **TOL)
        assert venv.unwrapped.core.true_dh == tables  # the same tables read again
    finally:
        venv.close()


# A jitter above the period: a late command holds back the next (last_arrival binds).
@pytest.mark.parametrize("realism", [{"action_delay": 0.01, "action_delay_jitter": 0.08}, "typical"])
def test_a_copy_of_the_single_env_mid_episode_goes_on_alike(realism):
    """The one-env pipeline's state (lists behind array properties) survives pickling with the env."""
    import pickle

    env = gym.make("UR3LineTracking-v0", sim="kinematic", realism=realism)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(10):
        env.step(rng.uniform(-0.3, 0.3, 6))
    copy = pickle.loads(pickle.dumps(env.unwrapped))
    for _ in range(20):
        action = rng.uniform(-0.3, 0.3, 6)
        obs, reward, _, _, info = env.step(action)
        obs_c, reward_c, _, _, info_c = copy.step(action)
        np.testing.assert_array_equal(obs_c, obs)
        assert reward_c == reward
        np.testing.assert_array_equal(info_c["q"], info["q"])
    env.close()
    copy.close()
