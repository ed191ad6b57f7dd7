"""The command pipeline: what happens to the commands between the action and the joints.

``CommandPipeline`` integrates N envs' delay, servo, speed-loop lag and acceleration bound exactly, piece by piece
between command arrivals; ``OneEnvPipeline`` is the same for one env on Python floats, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from ur3_gym.realism.settings import Realism

__all__ = ["CommandPipeline", "OneEnvPipeline"]


def _lag_piece(qd, u, h, tau: float, acc):
    """Exact motion over ``h`` of a speed that follows ``u`` with lag ``tau`` and acceleration bound ``acc``.

    ``qd' = clip((u - qd) / tau, -acc, acc)`` (with ``tau = 0``: a ramp at ``acc`` onto ``u``; with no bound
    the first-order lag; with neither the speed jumps to ``u``). Returns ``(dq, qd_end)``.
    """
    if tau == 0 and acc is None:
        return u * h, np.broadcast_to(u, np.shape(qd)).copy()
    e = u - qd
    mag = np.abs(e)
    sign = np.sign(e)
    if acc is None:
        t_sat = np.zeros_like(mag)
    else:
        t_sat = np.maximum(0.0, (mag - acc * tau) / acc)
    t1 = np.minimum(h, t_sat)
    a1 = 0.0 if acc is None else acc
    dq = qd * t1 + 0.5 * sign * a1 * t1**2
    qd1 = qd + sign * a1 * t1
    h2 = h - t1
    e1 = u - qd1
    if tau > 0:
        decay = np.exp(-h2 / tau)
        dq = dq + u * h2 - e1 * tau * (1.0 - decay)
        qd2 = u - e1 * decay
    else:  # the ramp reached u: the speed is u from there on
        dq = dq + u * h2
        qd2 = np.where(h2 > 0, u, qd1)
    return dq, qd2


def _lag_only_piece(qd, u, h, tau: float):
    """``_lag_piece`` of a lag without an acceleration bound (``tau > 0``, no ``acc``), in a third of the operations.

    The general form's ramp then lasts zero seconds: its terms (``qd * 0``, ``sign * 0 * 0``) are zeros, which
    leave every sum they enter as it is (but for the sign of a zero result), so the numbers are the same.
    """
    decay = np.exp(-h / tau)
    e = u - qd
    # u * h - e * tau * (1 - decay) and u - e * decay, in place where a temporary can be reused.
    dq = e * tau
    dq *= 1.0 - decay
    np.subtract(u * h, dq, out=dq)
    e *= decay
    return dq, np.subtract(u, e, out=e)


def _lag_piece_floats(qd: list, u: list, h: float, tau: float, acc) -> tuple[list, list]:
    """``_lag_piece`` (``_lag_only_piece`` where it applies) of one env on Python floats: the same operations.

    The exponential is numpy's (``math.exp`` differs from it in the last bit now and then); ``t1**2`` is
    ``t1 * t1`` as numpy computes a square.
    """
    if tau == 0 and acc is None:
        return [w * h for w in u], list(u)
    if acc is None:
        decay = float(np.exp(-h / tau))
        c = 1.0 - decay
        dq, qd2 = [], []
        for v, w in zip(qd, u, strict=True):
            e = w - v
            dq.append(w * h - e * tau * c)
            qd2.append(w - e * decay)
        return dq, qd2
    dq, qd2 = [], []
    for v, w in zip(qd, u, strict=True):
        e = w - v
        sign = 1.0 if e > 0 else (-1.0 if e < 0 else 0.0)
        t1 = min(h, max(0.0, (abs(e) - acc * tau) / acc))
        d = v * t1 + 0.5 * sign * acc * (t1 * t1)
        qd1 = v + sign * acc * t1
        h2 = h - t1
        e1 = w - qd1
        if tau > 0:
            decay = float(np.exp(-h2 / tau))
            dq.append(d + w * h2 - e1 * tau * (1.0 - decay))
            qd2.append(w - e1 * decay)
        else:  # the ramp reached u: the speed is u from there on
            dq.append(d + w * h2)
            qd2.append(w if h2 > 0 else qd1)
    return dq, qd2


class CommandPipeline:
    """What happens to N envs' commands between the action and the joints: delay, servo, lag, acceleration.

    A command issued at the start of a period arrives ``action_delay`` (+ jitter) later; until the first
    arrival the joints hold still. In velocity control an arrived command is a joint speed held until the next
    arrival; in position control it is a target (the previous target plus the period's increment) that the
    servo reaches within one period at a constant speed (at most the speed limit) and then holds. The speed
    that results follows with the first-order lag and the acceleration bound. The motion is integrated
    exactly, piece by piece between arrivals (``advance``), so any delay works, not only whole periods.

    State arrays are (N, ...) and every method works on all N envs at once (the single env is N = 1;
    ``OneEnvPipeline`` runs one env's on Python floats).

    Args:
        realism: The terms.
        num_envs: N.
        dt: Control period [s].
        qd_max: Joint speed limits (6,) [rad/s].
    """

    def __init__(self, realism: Realism, num_envs: int, dt: float, qd_max: np.ndarray) -> None:
        self.realism = realism
        self.n = num_envs
        self.dt = float(dt)
        self.qd_max = np.asarray(qd_max, dtype=float)
        self.position = realism.control == "position"
        self.tau = realism.velocity_time_constant
        self.acc = realism.max_joint_acceleration
        # Commands in flight at once: those issued within the longest delay, plus the one issued now.
        self.slots = int(math.ceil((realism.action_delay + realism.action_delay_jitter) / self.dt + 1e-9)) + 1
        n, m = num_envs, self.slots
        self.pending = np.zeros((n, m, 6))  # FIFO of commands in flight (speeds or targets)
        self.arrival = np.full((n, m), np.inf)  # their arrival times, relative to the current period's start
        self.last_arrival = np.full(n, -np.inf)  # the latest queued arrival (commands never overtake)
        self.q = np.zeros((n, 6))  # the joints the speed loop has reached (the kinematic backend's true joints)
        self.qd = np.zeros((n, 6))  # their speed
        self.active = np.zeros((n, 6))  # the speed command in force
        self.until = np.full(n, np.inf)  # end of the active position move (relative time), inf in velocity mode
        self.target = np.zeros((n, 6))  # position control: the latest target issued
        self._t = np.zeros(n)  # how far into the current period each env has been integrated [s]
        self._rows = np.arange(n)
        self._lag_only = self.tau > 0 and self.acc is None  # the typical speed loop: _lag_only_piece

    def reset(self, idx, q0: np.ndarray) -> None:
        """Envs ``idx`` start at rest at ``q0`` ((len(idx), 6) or (6,)) with nothing in flight."""
        self.pending[idx] = 0.0
        self.arrival[idx] = np.inf
        self.last_arrival[idx] = -np.inf
        self.q[idx] = q0
        self.qd[idx] = 0.0
        self.active[idx] = 0.0
        self.until[idx] = np.inf
        self.target[idx] = q0

    def send(self, actions: np.ndarray, jitter: np.ndarray | None) -> None:
        """Queue the period's commands: actions (N, 6) in [-1, 1], extra delays (N,) [s] or None."""
        if self.position:
            self.target = self.target + actions * self.qd_max * self.dt
            command = self.target
        else:
            command = actions * self.qd_max
        delay = self.realism.action_delay + (0.0 if jitter is None else jitter)
        arrival = np.maximum(delay, self.last_arrival)  # a new (N,) array
        self.last_arrival = arrival
        if np.isinf(self.arrival[:, 0]).all():  # every FIFO empty (the usual case): slot 0, without the gathers
            self.pending[:, 0] = command
            self.arrival[:, 0] = arrival
            return
        free = np.argmax(np.isinf(self.arrival), axis=1)  # the FIFO's first empty slot
        self.pending[self._rows, free] = command
        self.arrival[self._rows, free] = arrival

    def _arrive(self, hit: np.ndarray, command: np.ndarray, at: np.ndarray) -> None:
        every = hit.all()  # the usual case: the same values as the wheres, without them
        if self.position:
            speed = np.clip((command - self.q) / self.dt, -self.qd_max, self.qd_max)
            self.active = speed if every else np.where(hit[:, None], speed, self.active)
            self.until = at + self.dt if every else np.where(hit, at + self.dt, self.until)
        else:
            self.active = command.copy() if every else np.where(hit[:, None], command, self.active)

    def _piece(self, t0: np.ndarray, t1: np.ndarray) -> None:
        """Integrate from t0 to t1 (N,) under the active command."""
        h = (t1 - t0)[:, None]
        if not self._lag_only:
            dq, self.qd = _lag_piece(self.qd, self.active, h, self.tau, self.acc)
        elif h.any():
            dq, self.qd = _lag_only_piece(self.qd, self.active, h, self.tau)
        else:  # no time (an arrival at the period's end, a slot consumed before): exp(0) = 1 and dq = 0
            self.qd = self.active - (self.active - self.qd)
            return
        self.q = self.q + dq

    def _move(self, t0: np.ndarray, t1: np.ndarray) -> None:
        """Integrate from t0 to t1 (N,) under the active command (a position move ends at ``until``)."""
        if self.position:
            mid = np.clip(self.until, t0, t1)
            self._piece(t0, mid)
            ended = self.until <= t1
            self.active = np.where(ended[:, None], 0.0, self.active)
            self.until = np.where(ended, np.inf, self.until)
            t0 = mid
        self._piece(t0, t1)

    def advance(self, t_end: float) -> None:
        """Move every env from the period's current time to ``t_end`` [s after the period's start], in order.

        Call it with increasing ``t_end`` up to ``dt`` (PyBullet: once a substep; kinematic: once), then
        ``end_period()``.
        """
        t_end = float(t_end)
        t = self._t
        for m in range(self.slots):
            column = self.arrival[:, m]
            at = np.maximum(np.minimum(column, t_end), t)
            hit = column <= t_end
            self._move(t, at)
            if hit.any():  # else nothing arrives and nothing is consumed
                arrived = hit & np.isfinite(column)
                if arrived.any():
                    self._arrive(arrived, self.pending[:, m], at)
                self.arrival[:, m] = np.where(hit, -np.inf, column)  # consumed
            t = at
        t_end_arr = np.full(self.n, t_end)
        self._move(t, t_end_arr)
        self._t = t_end_arr

    def begin_period(self) -> None:
        """Start a control period at relative time 0."""
        self._t = np.zeros(self.n)

    def end_period(self) -> None:
        """Drop the consumed commands and shift every time by one period."""
        consumed = self.arrival == -np.inf
        # The order that puts the in-flight commands first, in FIFO order, as a stable argsort of ``consumed``
        # gives it. Commands arrive in the order they were queued, so the consumed ones are each row's first c
        # and the order is the rotation by c: slices when every row has the same c (the usual case: one command
        # a period), else a gather. A row that breaks the rule (a command queued into a consumed slot before
        # the period ended) takes the sort.
        first = consumed[0].tolist()
        c = first.count(True)
        if first == [True] * c + [False] * (self.slots - c) and (consumed == consumed[0]).all():
            arrival = self.arrival
            if c:
                arrival = np.concatenate([arrival[:, c:], np.full((self.n, c), np.inf)], axis=1)
                self.pending = np.concatenate([self.pending[:, c:], self.pending[:, :c]], axis=1)
            self.arrival = arrival - self.dt
        else:
            if (consumed[:, 1:] <= consumed[:, :-1]).all():
                order = (np.arange(self.slots) + consumed.sum(axis=1)[:, None]) % self.slots
            else:
                order = np.argsort(consumed, axis=1, kind="stable")
            flat = (self._rows * self.slots)[:, None] + order
            self.arrival = np.where(consumed, np.inf, self.arrival).reshape(-1)[flat] - self.dt
            self.pending = self.pending.reshape(-1, 6)[flat]
        self.last_arrival = self.last_arrival - self.dt
        self.until = self.until - self.dt

    # ------------------------------------------------------------------------------------------ state

    def get_state(self) -> dict:
        """Copies of every state array (for pickling and deepcopy)."""
        return {k: np.copy(getattr(self, k)) for k in ("pending", "arrival", "last_arrival", "q", "qd", "active",
                                                      "until", "target")}

    def set_state(self, state: dict) -> None:
        """Restore ``get_state()``."""
        for key, value in state.items():
            setattr(self, key, np.copy(value))


def _state_property(name: str, ndim: int) -> property:
    """A state array of ``OneEnvPipeline``, (1, ...) of ``ndim`` dimensions, held as ``_one_<name>``.

    A float for (1,), else the env's row as (nested) lists; a new array when read, stored whole when written.
    """
    key = f"_one_{name}"

    def get(self):
        return np.array([getattr(self, key)])

    def put(self, value) -> None:
        value = np.asarray(value, dtype=float)
        if ndim == 1:
            setattr(self, key, float(value.reshape(1)[0]))
        else:
            setattr(self, key, (value[0] if value.ndim == ndim else value).tolist())

    return property(get, put, doc=f"``CommandPipeline.{name}`` of the one env.")


class OneEnvPipeline(CommandPipeline):
    """``CommandPipeline`` of one env (N = 1) on Python floats: the same operations in the same order.

    On rows of six numbers numpy's per-call cost is most of the work, so the state lives in lists and floats;
    the (1, ...) state arrays of ``CommandPipeline`` (``q``, ``qd``, ``arrival``, ...) are properties, a new
    array when read and stored whole when written (``pipe.q = q``; writing into the array read changes
    nothing). The numbers are those of ``CommandPipeline`` with N = 1, bit for bit: numpy's exponential, and
    every sum and product in the batch's order.
    """

    pending = _state_property("pending", 3)
    arrival = _state_property("arrival", 2)
    last_arrival = _state_property("last_arrival", 1)
    q = _state_property("q", 2)
    qd = _state_property("qd", 2)
    active = _state_property("active", 2)
    until = _state_property("until", 1)
    target = _state_property("target", 2)
    _t = _state_property("t", 1)

    def __init__(self, realism: Realism, num_envs: int, dt: float, qd_max: np.ndarray) -> None:
        if num_envs != 1:
            raise ValueError(f"num_envs: OneEnvPipeline holds one env, got {num_envs}")
        self._qd_max_list = np.asarray(qd_max, dtype=float).tolist()
        super().__init__(realism, num_envs, dt, qd_max)

    def reset(self, idx, q0: np.ndarray) -> None:  # noqa: D102
        if np.arange(1)[idx].size == 0:
            return
        q0 = np.asarray(q0, dtype=float).reshape(6).tolist()
        m = self.slots
        self._one_pending, self._one_arrival = [[0.0] * 6 for _ in range(m)], [math.inf] * m
        self._one_last_arrival = -math.inf
        self._one_q, self._one_qd, self._one_active = list(q0), [0.0] * 6, [0.0] * 6
        self._one_until, self._one_target = math.inf, list(q0)

    def send(self, actions: np.ndarray, jitter) -> None:  # noqa: D102
        a = np.asarray(actions).reshape(6).tolist()
        if self.position:
            dt = self.dt
            self._one_target = [t + x * m * dt for t, x, m in zip(self._one_target, a, self._qd_max_list, strict=True)]
            command = list(self._one_target)
        else:
            command = [x * m for x, m in zip(a, self._qd_max_list, strict=True)]
        delay = self.realism.action_delay + (0.0 if jitter is None else float(jitter[0]))
        arrival = max(delay, self._one_last_arrival)
        self._one_last_arrival = arrival
        times = self._one_arrival
        free = next((m for m, at in enumerate(times) if math.isinf(at)), 0)  # np.argmax's first, or 0
        self._one_pending[free] = command
        times[free] = arrival

    def begin_period(self) -> None:  # noqa: D102
        self._one_t = 0.0

    def advance(self, t_end: float) -> None:  # noqa: D102
        t_end = float(t_end)
        times = self._one_arrival
        t = self._one_t
        for m, arrival in enumerate(times):
            at = max(min(arrival, t_end), t)
            self._move_one(t, at)
            if arrival <= t_end:
                if arrival != -math.inf:  # hit and finite
                    self._arrive_one(self._one_pending[m], at)
                times[m] = -math.inf
            t = at
        self._move_one(t, t_end)
        self._one_t = t_end

    def _arrive_one(self, command: list, at: float) -> None:
        if self.position:
            dt = self.dt
            self._one_active = [min(max((c - x) / dt, -m), m)
                                for c, x, m in zip(command, self._one_q, self._qd_max_list, strict=True)]
            self._one_until = at + dt
        else:
            self._one_active = list(command)

    def _move_one(self, t0: float, t1: float) -> None:
        if self.position:
            until = self._one_until
            mid = min(max(until, t0), t1)
            self._piece_one(mid - t0)
            if until <= t1:
                self._one_active, self._one_until = [0.0] * 6, math.inf
            t0 = mid
        self._piece_one(t1 - t0)

    def _piece_one(self, h: float) -> None:
        qd, active = self._one_qd, self._one_active
        if self._lag_only and h == 0:  # as CommandPipeline._piece: no time, no motion
            self._one_qd = [w - (w - v) for v, w in zip(qd, active, strict=True)]
            return
        dq, self._one_qd = _lag_piece_floats(qd, active, h, self.tau, self.acc)
        self._one_q = [x + d for x, d in zip(self._one_q, dq, strict=True)]

    def end_period(self) -> None:  # noqa: D102
        times = self._one_arrival
        order = [m for m, at in enumerate(times) if at != -math.inf] + [m for m, at in enumerate(times)
                                                                         if at == -math.inf]
        dt = self.dt
        self._one_arrival = [(math.inf if times[m] == -math.inf else times[m]) - dt for m in order]
        self._one_pending = [self._one_pending[m] for m in order]
        self._one_last_arrival -= dt
        self._one_until -= dt
