"""Adaptation that infers the arm: the episode's hidden parameters as targets and inputs of a student.

The privileged teacher acts on the episode's true arm (``env.unwrapped.privileged()``): its calibration draw
(the true DH table) and its command delay. A student sees neither. ``hidden_parameters`` turns what the teacher
reads into one normalised vector a row: the auxiliary target of a student with memory (its trunk trained to
estimate them from its last observations and commands, RMA's adaptation module, Kumar et al. 2021), or the extra
input of the upper bound, a student *given* them (``informed_student``: it acts only where the env's truth is
read, so it is no entry of the learner track). ``r2_by_group`` and ``linear_probe`` measure how well a student's
trunk knows them.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "PARAMETER_GROUPS",
    "PARAMETER_NAMES",
    "InformedStudentPolicy",
    "hidden_parameters",
    "informed_student",
    "linear_probe",
    "r2_by_group",
]

# The DH table's columns in the order of a realism deviation ([a, d, alpha, offset] per joint: realism.draws).
_COLUMNS = ("a", "d", "alpha", "offset")
PARAMETER_NAMES: tuple[str, ...] = (*(f"{c}{j + 1}" for c in _COLUMNS for j in range(6)), "delay")
PARAMETER_GROUPS: dict[str, tuple[int, ...]] = {
    **{c: tuple(range(6 * i, 6 * i + 6)) for i, c in enumerate(_COLUMNS)},
    "delay": (24,),
}


def hidden_parameters(truth: dict, nominal) -> np.ndarray:
    """The episode's hidden parameters of N envs as the privileged teacher reads them, normalised: (N, 25).

    Each DH deviation (true minus nominal table, ``[a, d, alpha, offset]`` of joints 1..6, column by column) less
    the realism's fixed ``dh_error``, over the realism's ``dh_error_std`` of its column (a standard normal per
    entry under a calibration draw; 0 where the column is not drawn). Then the command delay the teacher models
    (``action_delay`` plus the jitter's mean, ``PrivilegedTeacher``) placed in the realism's delay range
    ``[action_delay, action_delay + action_delay_jitter]`` as ``2 (delay - low) / (high - low) - 1`` (0 at the
    range's middle; 0 without jitter). Under one realism every episode has the same delay (the jitter is drawn
    per command, and the teacher reads its mean only): that target is then a constant.

    Args:
        truth: ``env.unwrapped.privileged()`` of a native vector env (``dh``: N tables, ``realism``), or
            ``teachers.batch_truth`` of a single env's.
        nominal: The nominal DH table (``env.unwrapped.robot.dh``).

    Returns:
        (N, 25) float32, in ``PARAMETER_NAMES``' order.
    """
    realism = truth["realism"]
    tables = truth["dh"]
    true = np.stack([np.stack([np.asarray(getattr(t, c), dtype=float) for c in _COLUMNS]) for t in tables])
    base = np.stack([np.asarray(getattr(nominal, c), dtype=float) for c in _COLUMNS])  # (4, 6)
    deviation = true - base  # (N, 4, 6)
    if realism.dh_error is not None:
        deviation = deviation - np.asarray(realism.dh_error, dtype=float).T
    std = np.asarray(realism.dh_error_std, dtype=float)[:, None]
    scaled = np.divide(deviation, std, out=np.zeros_like(deviation), where=std > 0)
    jitter = float(realism.action_delay_jitter)
    delay = 0.0 if jitter <= 0 else 2.0 * (0.5 * jitter) / jitter - 1.0  # the teacher's mean: the range's middle
    out = np.concatenate([scaled.reshape(len(tables), 24), np.full((len(tables), 1), delay)], axis=1)
    return out.astype(np.float32)


def r2_by_group(estimate: np.ndarray, target: np.ndarray) -> dict[str, float | None]:
    """The coefficient of determination of each parameter group (``PARAMETER_GROUPS``), its entries pooled.

    ``1 - sum (estimate - target)^2 / sum (target - mean)^2`` over the group's entries and rows (each entry about
    its own mean); None for a group whose targets do not vary (the delay under one realism). Also ``"dh"``: the
    24 deviations pooled.
    """
    estimate, target = np.asarray(estimate, dtype=float), np.asarray(target, dtype=float)
    groups = {**PARAMETER_GROUPS, "dh": tuple(range(24))}
    out: dict[str, float | None] = {}
    for name, idx in groups.items():
        t, e = target[:, idx], estimate[:, idx]
        total = float(np.sum((t - t.mean(axis=0)) ** 2))
        out[name] = None if total <= 1e-12 * t.size else 1.0 - float(np.sum((e - t) ** 2)) / total
    return out


def linear_probe(train: tuple[np.ndarray, np.ndarray], test: np.ndarray, groups: np.ndarray | None = None,
                 ridges: tuple[float, ...] = (1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)) -> np.ndarray:  # fmt: skip
    """A ridge regression of targets on features, fitted on ``train`` and applied to the ``test`` features.

    The probe of a student trained without the adaptation target: how much of the hidden parameters its trunk
    holds, read linearly (as the adaptation head reads them). The targets are constant over an episode, so a
    probe of as many features as episodes could fit each episode's own targets: with ``groups`` (each training
    row's episode) the penalty is chosen on held-out episodes (two folds of the episodes), else the smallest.

    Args:
        train: ``(features (n, f), targets (n, p))``.
        test: Features (m, f).
        groups: (n,) episode labels of the training rows, or None.
        ridges: The penalties tried, relative to the features' mean variance.

    Returns:
        (m, p) estimates.
    """
    X, Y = (np.asarray(a, dtype=float) for a in train)

    def solve(X, Y, ridge):
        mu, nu = X.mean(axis=0), Y.mean(axis=0)
        Xc = X - mu
        gram = Xc.T @ Xc
        penalty = ridge * max(float(np.trace(gram)) / len(gram), 1e-12)
        W = np.linalg.solve(gram + penalty * np.eye(len(gram)), Xc.T @ (Y - nu))
        return lambda F: (np.asarray(F, dtype=float) - mu) @ W + nu

    ridge = min(ridges)
    if groups is not None and len(ridges) > 1:
        labels = np.unique(groups)
        fold = np.isin(groups, labels[::2])
        errors = []
        for r in ridges:
            error = 0.0
            for inside in (fold, ~fold):
                error += float(np.sum((solve(X[inside], Y[inside], r)(X[~inside]) - Y[~inside]) ** 2))
            errors.append(error)
        ridge = ridges[int(np.argmin(errors))]
    return solve(X, Y, ridge)(test)


class InformedStudentPolicy:
    """A student given the episode's true parameters, as a policy of an env: it reads the env's truth.

    The upper bound of adaptation (``StudentArchitecture.privileged_inputs``): each call appends
    ``hidden_parameters`` of ``env.unwrapped.privileged()`` to the student's memory of observations and
    commands (``History``), as the training's labels were collected. It reads the truth, as the privileged
    teacher does: a ceiling, not an entry of the learner track. Call it once per step of ``env`` (a single env,
    one observation a call, or a native vector env, its batch), in order.

    Args:
        model: The student (``privileged_inputs`` > 0).
        env: The env it acts in.
    """

    def __init__(self, model, env) -> None:
        from ur3_gym.policies.inference import deterministic_actor
        from ur3_gym.policies.io import History

        if not model.privileged_inputs:
            raise ValueError("InformedStudentPolicy: the model reads no true parameters (privileged_inputs 0)")
        self.model, self.env = model, env
        width = (int(np.prod(model.observation_space.shape)) - 6 * model.command_history
                 - model.privileged_inputs) // model.frame_stack  # fmt: skip
        self.history = History(model.frame_stack, model.command_history, width)
        self._actor = deterministic_actor(model)
        self._started = False

    @property
    def robot(self):
        """The env's robot (``controllers.check_robot``)."""
        return self.env.unwrapped.robot

    def reset(self) -> None:
        """Start a new episode at the next call (a stateful policy: the evaluation plays its episodes in turn)."""
        self._started = False

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The action(s) (6,) or (n, 6) of the observation(s), from the memory and the env's true parameters."""
        from ur3_gym.env.observation import episode_starts
        from ur3_gym.imitation.teachers import batch_truth

        raw = np.asarray(observation, dtype=np.float32)
        obs = raw.reshape(-1, raw.shape[-1])
        start = episode_starts(obs, episode_start)
        if not self._started:
            start[:], self._started = True, True
        base = self.env.unwrapped
        truth = base.privileged()
        truth = batch_truth(truth) if np.ndim(truth["q"]) == 1 else truth
        memory = np.concatenate([self.history.push(obs, start), hidden_parameters(truth, base.robot.dh)], axis=1)
        action, _ = self._actor.predict(memory, deterministic=True)
        self.history.record(action)
        return (action[0] if raw.ndim == 1 else action), state

    def __repr__(self) -> str:
        return f"InformedStudentPolicy(privileged_inputs={self.model.privileged_inputs})"


def informed_student(env, model: str) -> InformedStudentPolicy:
    """The ``python:`` factory of a student given the truth (the upper bound of adaptation; it reads the env's truth).

    ``python:ur3_gym.imitation.adaptation:informed_student:model=PATH`` scores it like any policy, episode by
    episode (it reads its own env's truth, as the privileged teacher's ``privileged_policy``).

    Args:
        env: The env it acts in.
        model: Path of the student's zip (trained with ``train.py --privileged-inputs``).
    """
    from ur3_gym.policies.students import DAgger

    return InformedStudentPolicy(DAgger.load(str(model), device="cpu"), env)
