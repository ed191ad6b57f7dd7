"""Linear time-varying MPC of the flange pose over a previewed reference: its QP, built each step and solved by OSQP.

The controller (``ur3_gym.controllers.MPC``, spec ``mpc``) reads the observation; this module plans. Each control
step, for each of N arms:

1. The joints over the horizon from the command pipeline's model (``estimation.PipelineModel``: the commands in
   flight, the delay, the speed loop's lag), linear in the plan ``u_0 .. u_{H-1}``, and the path ``q_bar`` that the
   previous plan (shifted by one period) gives: the point of the linearisation.
2. The nominal kinematics along that path (flange poses, Jacobians), corrected by the pose offset or calibration
   the controller knows, and the pose errors ``c_j`` to the desired poses ``t_{k+1} .. t_{k+H}``.
3. The QP ``min sum_j |c_j - J_j (q_j - q_bar_j)|^2_W + l^2 sum_j (rate |u_j - u_{j-1}|^2 + smoothing
   |u_j - 2 u_{j-1} + u_{j-2}|^2)`` (``l = reach dt``) subject to ``|u_j| <= qd_max``,
   ``|v_{j+1} - v_j| <= a_max dt`` and ``q_min <= q_j <= q_max``, in the variables ``z = u / qd_max`` (the
   actions), solved by OSQP warm-started from the shifted plan, with the active set of OSQP's answer then solved
   exactly (a dense KKT system and a few active-set moves; kept where it checks as the optimum).
4. The first command of the plan; where no plan checks as the optimum (infeasible, out of iterations), the
   previous plan's next one, counted in ``fallbacks``.

The QP keeps its sparsity: each arm's OSQP problem is set up once (P's upper triangle dense, A's pattern fixed:
the constraints are the same linear functions of the plan every step) and updated in its numbers only.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ur3_gym import kinematics as kin
from ur3_gym.estimation import PipelineModel, calibration_jacobian, corrected_pose, pose_error

__all__ = ["OSQP_SETTINGS", "POSITION_MARGIN", "ArmState", "QPWeights", "TrackingQP", "exact_active_set",
           "import_osqp"]

# OSQP's settings: its own polishing is off (it prints to stdout when it finds no active set; the exact solve of
# the active set below does that job), the tolerances where the warm-started solves converge in tens of iterations.
OSQP_SETTINGS = {"verbose": False, "polishing": False, "warm_starting": True, "eps_abs": 1e-6, "eps_rel": 1e-6,
                 "max_iter": 4000, "adaptive_rho": True}  # fmt: skip
POSITION_MARGIN = 0.01  # [rad]: the joints' bounds in the plan, inside the limits (what a mismatch may overshoot)
# The exact active-set solve: a bound met to this share of its size, and at most this many active-set moves.
ACTIVE_SET_TOL = 1e-9
ACTIVE_SET_STEPS = 8


def import_osqp():
    """The ``osqp`` module (1.0 or later), or an ImportError that says how to install it."""
    try:
        import osqp
    except ImportError:
        raise ImportError("mpc: the controller solves its QP with OSQP, which is not installed: "
                          "pip install 'ur3-gym[mpc]' (or pip install osqp)") from None  # fmt: skip
    if not hasattr(osqp, "SolverStatus"):
        raise ImportError(f"mpc: expected osqp >= 1.0 (its SolverStatus API), got {getattr(osqp, '__version__', '?')}")
    return osqp


@dataclasses.dataclass(frozen=True)
class QPWeights:
    """The shape and weights of the MPC's QP: what ``TrackingQP`` is built from besides the robot and its model.

    Args:
        horizon: H, the periods planned (>= 1).
        rate: Weight of the command-rate term ``|u_j - u_{j-1}|^2`` (>= 0), relative to the flange motion such a
            change makes over a period at the arm's reach: the term is ``rate (reach dt)^2 |u_j - u_{j-1}|^2``.
        orientation_weight: w of the pose error ``[e_p; w e_phi]`` [m/rad] (the reward's is 0.1).
        acceleration: Bound on each joint's mean acceleration over a period [rad/s^2], or None for none.
        smoothing: Weight of the second differences ``|u_j - 2 u_{j-1} + u_{j-2}|^2`` (>= 0), relative as ``rate``;
            a row's first plan drops its two terms that tie it to the commands before the episode.
        bounds: False: no constraint at all (speeds, accelerations, positions unbounded), for checks of the law.
        osqp: OSQP settings over ``OSQP_SETTINGS``.
    """

    horizon: int
    rate: float
    orientation_weight: float
    acceleration: float | None
    smoothing: float = 0.0
    bounds: bool = True
    osqp: dict | None = None


@dataclasses.dataclass
class ArmState:
    """Where a step's QPs start, for n arms: joints, speeds, the commands sent, and the pose model's correction.

    Args:
        q: Joints now (n, 6) [rad].
        v: Joint speeds now (n, 6) [rad/s].
        past: The commands sent before now (n, >= max(pending, 2), 6) [rad/s], newest first.
        offset: A constant pose correction (n, 6) (base-frame twist) of the nominal FK, or None.
        calibration: Or an estimated DH deviation (n, 24) whose correction is taken at each point of the path.
        starts: (n,) bools: rows whose episode begins now (their first plan is not tied to earlier commands).
    """

    q: np.ndarray
    v: np.ndarray
    past: np.ndarray
    offset: np.ndarray | None = None
    calibration: np.ndarray | None = None
    starts: np.ndarray | None = None


class TrackingQP:
    """The MPC's QP for N arms: built from the model and the kinematics each step, solved by one OSQP per arm.

    Args:
        robot: The robot model: nominal table, speed and position limits.
        model: The command pipeline's model.
        weights: The QP's horizon, weights and bounds.

    Attributes:
        fallbacks: Steps (over every arm) without a plan that checks as the optimum, where the previous plan's
            next command was sent (``solve``).
        rescued: Steps where OSQP did not report the problem solved but the exact solve of its active set checked
            as the optimum (and was sent).
        solves: QPs solved (over every arm).
        plan: (N, H, 6) the last plan of each arm, as actions (commands over the speed limits).
    """

    def __init__(self, robot, model: PipelineModel, weights: QPWeights) -> None:
        self.robot = robot
        self.model = model
        self.H = H = int(weights.horizon)
        self.rate = float(weights.rate)
        self.smoothing = float(weights.smoothing)
        self.acceleration = None if weights.acceleration is None else float(weights.acceleration)
        self.bounds = bool(weights.bounds)
        self.settings = {**OSQP_SETTINGS, **(weights.osqp or {})}
        self._weight = np.array([1.0, 1.0, 1.0] + [float(weights.orientation_weight) ** 2] * 3)
        self._qd_max = robot.qd_max_array
        self.F, self.E, self.S = model.condensed(H)
        nz = 6 * H
        self.nz = nz
        # Rate term |D z - d0|^2 with (D z)_j = l qd_max (z_j - z_{j-1}), z_{-1} the last command (in d0). The
        # command terms are in metres (l = reach dt: a command change times the period and the reach is the
        # flange's motion), so that one weight means the same on every arm and at every control rate.
        length = robot.reach * model.dt
        D = np.eye(nz) - np.eye(nz, k=-6)
        D *= np.tile(self._qd_max, H)[:, None] * length
        self._DtD = D.T @ D
        self._D0 = D[:6].T  # the first block's rows: d0 enters the linear term as D^T d0
        # Smoothing term |D2 z + c2|^2: second differences u_j - 2 u_{j-1} + u_{j-2}, the past two commands in c2.
        D2 = np.eye(nz) - 2.0 * np.eye(nz, k=-6) + np.eye(nz, k=-12)
        D2 *= np.tile(self._qd_max, H)[:, None] * length
        self._D2tD2 = D2.T @ D2
        self._D2_first = D2[:12]  # the rows that the past commands enter
        self.A, self._kinds = self._constraints()
        # P's upper triangle, dense, in CSC order (column by column, rows 0..c): the pattern OSQP keeps.
        self._triu_rows = np.concatenate([np.arange(c + 1) for c in range(nz)])
        self._triu_cols = np.repeat(np.arange(nz), np.arange(1, nz + 1))
        self._triu_ptr = np.concatenate([[0], np.cumsum(np.arange(1, nz + 1))])
        self._solvers: list = []
        self.plan = np.zeros((0, H, 6))
        self._duals = np.zeros((0, len(self.A)))
        self._scale = np.ones(0)
        self._stale = np.zeros(0, dtype=np.int64)  # steps since each arm's last plan that checked as optimal
        self._q0 = np.zeros((0, 6))  # the joints of the QPs built last
        self.fallbacks = 0
        self.rescued = 0
        self.solves = 0

    # ---------------------------------------------------------------------------------------------- constraints

    def _constraints(self) -> tuple[np.ndarray, list[str]]:
        """A (m, 6H), constant: the speeds, the speed changes and the joints as linear functions of z."""
        H, scale = self.H, self._qd_max
        blocks, kinds = [np.eye(self.nz)], ["speed"]
        # Per joint a: row (j, a) has coefficient coef[j, i] * qd_max[a] on z_(i, a).
        expand = lambda coef: np.einsum("ji,ab->jaib", coef, np.diag(scale)).reshape(6 * H, 6 * H)  # noqa: E731
        if self.bounds and self.acceleration is not None:
            Sv = self.S[:, 1, :]
            blocks.append(expand(Sv - np.vstack([np.zeros((1, H)), Sv[:-1]])))
            kinds.append("acceleration")
        if self.bounds:
            blocks.append(expand(self.S[:, 0, :]))
            kinds.append("position")
        return np.vstack(blocks), kinds

    def _limits(self, q_free, v_free, q0, v0) -> tuple[np.ndarray, np.ndarray]:
        """(l, u) (n, m) of the constraints for the free response q_free, v_free (n, H, 6) from q0, v0 (n, 6)."""
        n = len(q_free)
        if not self.bounds:
            return np.full((n, self.nz), -np.inf), np.full((n, self.nz), np.inf)
        lo, hi = [-np.ones((n, self.nz))], [np.ones((n, self.nz))]
        if self.acceleration is not None:
            dv = np.diff(np.concatenate([v0[:, None], v_free], axis=1), axis=1).reshape(n, -1)
            step = self.acceleration * self.model.dt
            lo.append(-step - dv)
            hi.append(step - dv)
        robot = self.robot
        # A margin inside the limits for what the model misses (a jittered arrival), never closer than the arm is.
        q_min = np.minimum(robot.q_min_array + POSITION_MARGIN, np.maximum(q0, robot.q_min_array))[:, None]
        q_max = np.maximum(robot.q_max_array - POSITION_MARGIN, np.minimum(q0, robot.q_max_array))[:, None]
        lo.append((q_min - q_free).reshape(n, -1))
        hi.append((q_max - q_free).reshape(n, -1))
        return np.concatenate(lo, axis=1), np.concatenate(hi, axis=1)

    # ---------------------------------------------------------------------------------------------- the QP

    def free_response(self, q0: np.ndarray, v0: np.ndarray, past: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joints and speeds (n, H, 6) at t_{k+1} .. t_{k+H} under a zero plan, from (q0, v0) and the past commands."""
        F, E = self.F, self.E
        q = F[:, 0, 0, None, None] * q0[None] + F[:, 0, 1, None, None] * v0[None]
        v = F[:, 1, 0, None, None] * q0[None] + F[:, 1, 1, None, None] * v0[None]
        past = past[:, : self.model.pending]
        q = np.swapaxes(q, 0, 1) + np.einsum("jp,npa->nja", E[:, 0], past)
        v = np.swapaxes(v, 0, 1) + np.einsum("jp,npa->nja", E[:, 1], past)
        return q, v

    def build(self, state: ArmState, p_desired, R_desired, z_bar) -> dict:
        """The QPs of n arms, linearised along the path of plans ``z_bar`` (n, H, 6).

        Args:
            state: Where the arms are: joints, speeds, the commands sent, the pose model's correction.
            p_desired: Desired positions at t_{k+1} .. t_{k+H} (n, H, 3) [m].
            R_desired: Desired orientations there (n, H, 3, 3).
            z_bar: The plans to linearise about (n, H, 6), as actions.

        Returns:
            ``P`` (n, 6H, 6H), ``q`` (n, 6H), ``l``, ``u`` (n, m), the path ``q_bar`` (n, H, 6) and ``scale`` (n,):
            the QP is ``min 1/2 z^T P z + q^T z`` s.t. ``l <= A z <= u``, its cost scaled by ``scale``.
        """
        q0, v0, past, offset, calibration, starts = (state.q, state.v, state.past, state.offset, state.calibration,
                                                     state.starts)  # fmt: skip
        n, H = len(q0), self.H
        q_free, v_free = self.free_response(q0, v0, past)
        Sq = self.S[:, 0, :]
        q_bar = q_free + np.einsum("ji,nia->nja", Sq, z_bar * self._qd_max)
        flat = q_bar.reshape(-1, 6)
        if calibration is not None:
            T, J, G = calibration_jacobian(flat, self.robot.dh)
            twist = np.einsum("mij,mj->mi", G, np.repeat(calibration, H, axis=0))
        else:
            T, J = kin.fk_and_jacobian(flat, self.robot.dh)
            twist = np.zeros((len(flat), 6)) if offset is None else np.repeat(offset, H, axis=0)
        p_bar, R_bar = corrected_pose(T, twist)
        c = pose_error(p_desired.reshape(-1, 3), R_desired.reshape(-1, 3, 3), p_bar, R_bar).reshape(n, H, 6)
        J = J.reshape(n, H, 6, 6)
        # M[(j, a), (i, b)] = S[j, i] J_j[a, b] qd_max[b]: the pose at t_{k+1+j} per unit of action (i, b).
        M = np.einsum("ji,njab->njaib", Sq, J * self._qd_max).reshape(n, 6 * H, 6 * H)
        W = np.tile(self._weight, H)
        g = c.reshape(n, -1) + np.einsum("nrc,nc->nr", M, z_bar.reshape(n, -1))
        MtW = np.swapaxes(M, 1, 2) * W
        P = 2.0 * (MtW @ M + self.rate * self._DtD + self.smoothing * self._D2tD2)
        length = self.robot.reach * self.model.dt
        q = -2.0 * (np.einsum("ncr,nr->nc", MtW, g) + self.rate * length * (past[:, 0] @ self._D0.T))
        if self.smoothing:
            c2 = length * np.concatenate([-2.0 * past[:, 0] + past[:, 1], past[:, 0]], axis=1)  # (n, 12)
            q = q + 2.0 * self.smoothing * (c2 @ self._D2_first)
            if starts is not None and starts.any():
                # A row's first plan starts from rest with nothing in flight: its first two rows, which tie the plan
                # to the commands before it, go (the term damps the loop of re-plans; a first plan closes none).
                P[starts] -= 2.0 * self.smoothing * (self._D2_first.T @ self._D2_first)
                q[starts] -= 2.0 * self.smoothing * (c2[starts] @ self._D2_first)
        # One cost scale per arm (P's mean diagonal to 1): OSQP's tolerances are absolute and the pose terms tiny.
        scale = 1.0 / np.maximum(np.einsum("nii->n", P) / self.nz, 1e-300)
        self._q0 = q0
        lower, upper = self._limits(q_free, v_free, q0, v0)
        return {"P": P * scale[:, None, None], "q": q * scale[:, None], "l": lower, "u": upper, "q_bar": q_bar,
                "scale": scale}  # fmt: skip

    # ---------------------------------------------------------------------------------------------- solving

    def reset(self, n: int) -> None:
        """Forget every plan and solver (a batch of another size)."""
        self._solvers = [None] * n
        self.plan = np.zeros((n, self.H, 6))
        self._duals = np.zeros((n, len(self.A)))
        self._scale = np.ones(n)
        self._stale = np.zeros(n, dtype=np.int64)
        self._q0 = np.zeros((n, 6))

    def shifted(self, rows_start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The plans (n, H, 6) and duals (n, m) moved on by one period (the last one held); zeros where starting.

        Call it once a step, before ``build``: the rows of ``rows_start`` also forget their stale plans.
        """
        z = np.concatenate([self.plan[:, 1:], self.plan[:, -1:]], axis=1)
        blocks = self._duals.reshape(len(self._duals), len(self._kinds), self.H, 6)
        y = np.concatenate([blocks[:, :, 1:], blocks[:, :, -1:]], axis=2).reshape(len(self._duals), -1)
        z[rows_start], y[rows_start] = 0.0, 0.0
        self._stale[rows_start] = 0
        return z, y

    def _solver(self, i: int, P, q, lower, upper):
        """Arm i's OSQP problem: set up on its first QP, its numbers updated after."""
        Px = P[self._triu_rows, self._triu_cols]
        solver = self._solvers[i]
        if solver is None:
            import scipy.sparse as sp

            osqp = import_osqp()
            solver = osqp.OSQP()
            solver.setup(sp.csc_matrix((Px, self._triu_rows, self._triu_ptr), shape=(self.nz, self.nz)), q,
                         sp.csc_matrix(self.A), lower, upper, **self.settings)  # fmt: skip
            self._solvers[i] = solver
        else:
            solver.update(Px=Px, q=q, l=lower, u=upper)
        return solver

    def solve(self, qp: dict, z_bar: np.ndarray, y_bar: np.ndarray) -> np.ndarray:
        """Solve the n QPs of ``build``; keep each plan; the plans (n, H, 6) as actions.

        Each arm's answer is OSQP's, its active set then solved exactly (``exact_active_set``). Where OSQP does not
        report the problem solved (infeasible, out of iterations) and that exact solve does not check as the
        optimum either, the arm keeps ``z_bar``, the previous plan moved on by a period, whose first command is the
        previous plan's next one, and ``fallbacks`` counts the step; a joint at its position bound is not driven
        further out by it, and once a plan has no command left (H such steps in a row) the arm is told to stop
        (zero speeds) rather than to hold its last command.
        """
        osqp = import_osqp()
        n = len(z_bar)
        solved = osqp.SolverStatus.OSQP_SOLVED
        for i in range(n):
            P, q, lower, upper = qp["P"][i], qp["q"][i], qp["l"][i], qp["u"][i]
            solver = self._solver(i, P, q, lower, upper)
            ratio = qp["scale"][i] / self._scale[i]
            solver.warm_start(x=z_bar[i].reshape(-1), y=y_bar[i] * ratio)
            result = solver.solve(raise_error=False)
            self._scale[i] = qp["scale"][i]
            self.solves += 1
            x, y, optimal = exact_active_set(P, q, self.A, lower, upper, result.x, result.y)
            if result.info.status_val != solved and not optimal:
                self.fallbacks += 1
                self._stale[i] += 1
                self.plan[i] = z_bar[i] if self._stale[i] < self.H else 0.0
                if self.bounds:  # no joint past its bound is driven further out by the old plan
                    q0, robot = self._q0[i], self.robot
                    out = ((q0 >= robot.q_max_array - POSITION_MARGIN) & (self.plan[i] > 0)) | (
                        (q0 <= robot.q_min_array + POSITION_MARGIN) & (self.plan[i] < 0))
                    self.plan[i][out] = 0.0
                self._duals[i] = y_bar[i] * ratio
                continue
            if result.info.status_val != solved:
                self.rescued += 1
            self._stale[i] = 0
            self.plan[i] = x.reshape(self.H, 6)
            self._duals[i] = y
        return self.plan.copy()


def exact_active_set(P, q, A, lower, upper, x, y) -> tuple[np.ndarray, np.ndarray, bool]:
    """The optimum of ``min 1/2 x^T P x + q^T x, lower <= A x <= upper`` from an approximate solution's active set.

    The first active set is OSQP's polishing rule (``A x - l < -y``: at the lower bound; ``u - A x < y``: at the
    upper); the KKT system of those constraints as equalities is solved densely. An active constraint whose
    multiplier has the wrong sign then leaves the set, else the most violated constraint joins it (at most
    ``ACTIVE_SET_STEPS`` such moves: a primal-dual active-set method from a nearly right start). Kept once the
    result checks as the optimum (every constraint met to ``ACTIVE_SET_TOL`` of its bound's size, every active
    multiplier of the right sign, the KKT stationarity); else the approximate ``(x, y)`` is returned as given.

    Returns:
        ``(x, y, optimal)``: the solution, its multipliers, and whether they check as the optimum.
    """
    l, u = lower, upper  # noqa: E741 (the QP's names)
    tol = ACTIVE_SET_TOL
    n = len(x)
    Ax = A @ x
    side = np.where(Ax - l < -y, -1, np.where(u - Ax < y, 1, 0))  # -1: at the lower bound, +1: the upper, 0: free
    slack = tol * (1.0 + np.abs(np.where(np.isfinite(l), l, 0.0)) + np.abs(np.where(np.isfinite(u), u, 0.0)))
    scale = 1e-9 * (1.0 + np.abs(q).max())
    for _ in range(ACTIVE_SET_STEPS + 1):
        active = np.flatnonzero(side)
        k = len(active)
        K = np.zeros((n + k, n + k))
        K[:n, :n] = P
        K[:n, n:] = A[active].T
        K[n:, :n] = A[active]
        rhs = np.concatenate([-q, np.where(side[active] < 0, l[active], u[active])])
        try:
            sol = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:  # dependent active rows (a joint at a position and a speed bound at once)
            sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        x_new, nu = sol[:n], sol[n:]
        if not (np.isfinite(sol).all() and np.allclose(P @ x_new + q + A[active].T @ nu, 0.0, atol=scale)):
            break
        wrong = np.where(side[active] < 0, nu, -nu)  # > 0: a multiplier of the wrong sign
        if k and wrong.max() > tol:
            side[active[np.argmax(wrong)]] = 0
            continue
        Ax_new = A @ x_new
        over = np.maximum(l - slack - Ax_new, Ax_new - u - slack)
        if over.max() > 0:
            worst = int(np.argmax(over))
            side[worst] = -1 if Ax_new[worst] < l[worst] else 1
            continue
        y_new = np.zeros_like(y)
        y_new[active] = nu
        return x_new, y_new, True
    return x, y, False
