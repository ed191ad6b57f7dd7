"""Anyone's policy as the evaluation's: an SB3-style ``predict`` object, a plain callable or a ``torch.nn.Module``.

``UserPolicy`` wraps what a user brings, with a label, behind SB3's ``predict(observation, state,
episode_start, deterministic)``, the one interface every episode runner calls. It checks every action (its
shape, its dtype, that it is finite) and names the policy, the shape it gave and the one expected; an action is
never clipped into the metrics silently. A policy that raises is reported as a ``PolicyFailure`` that names it.

What a policy may be:

* an object with SB3's ``predict(observation, state=None, episode_start=None, deterministic=True)`` (an SB3
  model, an skrl or tianshou agent behind a small adapter, a user's MPC);
* a plain callable ``observation -> action``;
* a ``torch.nn.Module``, called on float32 tensors without gradients (batched: ``(N, 39) -> (N, 6)``);
* any of these declared batched (a ``batched = True`` attribute, or ``batched(fn)``): the batched suite path
  calls it once per step with every reference's observation; an unbatched one is called row by row;
* optionally with ``reset()``, called at each episode start: such a stateful policy, unless batched, plays its
  episodes one after the other (one state cannot serve a batch of episodes at once).

An action is a numpy array, a tensor (anything with ``__array__``) or a (nested) list or tuple of numbers, of
shape (6,), or (N, 6) from a batched policy. Anything else (a dict, a string, ``None``, a list of arrays) is
refused with one line naming the policy, what it returned and what is expected. A callable or module that returns
``(action, state)``, the shape of SB3's ``predict``, is refused too rather than guessed at: a tuple of two arrays
can as well be a batch of two actions. Only ``predict`` returns ``(action, state)``; a policy that keeps a state
between calls does so in an object with ``predict`` (or ``reset()``).
"""

from __future__ import annotations

import numbers
from collections.abc import Callable

import numpy as np

from ur3_gym.env.observation import episode_starts
from ur3_gym.errors import PolicyFailure  # raised here; below the command lines' helpers, which report it

__all__ = ["PolicyActionError", "PolicyFailure", "UserPolicy", "batched", "describe_value", "is_batchable",
           "user_policy"]


class PolicyActionError(ValueError):
    """An action of the wrong shape or dtype, or not finite: the policy's label, what it gave, what was expected."""


class _Batched:
    """A callable declared batched: ``(N, obs) -> (N, 6)`` in one call (``batched(fn)``)."""

    batched = True

    def __init__(self, fn: Callable) -> None:
        if not callable(fn):
            raise TypeError(f"batched: expected a callable (N, obs) -> (N, 6), got {type(fn).__name__}")
        self.fn = fn
        self.label = getattr(fn, "label", None) or getattr(fn, "__name__", None)

    def __call__(self, observations):
        return self.fn(observations)


def batched(fn: Callable) -> _Batched:
    """Declare ``fn`` batched: the evaluation calls it once per step on every reference's observation (N, 39)."""
    return _Batched(fn)


def _is_module(policy) -> bool:
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is in the train extra
        return False
    return isinstance(policy, torch.nn.Module)


class UserPolicy:
    """A user's policy behind SB3's ``predict``, with a label and checked actions.

    Args:
        policy: An object with ``predict``, a callable, or a ``torch.nn.Module`` (see the module docstring).
        label: How records, tables and errors name it.
        batched: Whether it takes a batch (N, obs) in one call; default: its ``batched`` attribute, True for a
            ``torch.nn.Module`` and for an SB3 model, else False.

    Raises:
        TypeError: ``policy`` is none of these.
    """

    def __init__(self, policy, label: str, batched: bool | None = None) -> None:
        if _is_module(policy):
            self.kind = "module"
        elif callable(getattr(policy, "predict", None)):
            self.kind = "predict"
        elif callable(policy):
            self.kind = "callable"
        else:
            raise TypeError(
                f"policy {label!r}: expected an object with predict(observation, ...), a callable observation -> "
                f"action or a torch.nn.Module, got {type(policy).__name__}"
            )
        self.policy = policy
        self.label = str(label)
        default = self.kind == "module" or _is_sb3(policy)
        self.batched = bool(getattr(policy, "batched", default) if batched is None else batched)
        reset = getattr(policy, "reset", None)
        self._reset = reset if callable(reset) and self.kind != "module" else None
        self.robot = getattr(policy, "robot", None)  # controllers.check_robot reads it
        self._steps = 0
        # How errors name it: the label, and the function behind it where the label alone may not say which
        # (``evaluate_policy(fn)`` labels a function by its type's name).
        target = getattr(policy, "fn", policy) if isinstance(policy, _Batched) else policy
        where = f"{getattr(target, '__module__', '')}.{getattr(target, '__qualname__', '')}".strip(".")
        named = self.kind == "callable" and hasattr(target, "__qualname__") and where != self.label
        self._name = f"{self.label!r}" + (f" ({where})" if named else "")

    @property
    def stateful(self) -> bool:
        """Whether it keeps a state across steps (it has ``reset()``)."""
        return self._reset is not None

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The action (6,) of an observation, or actions (N, 6) of a batch; SB3's ``predict`` signature."""
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        batch = obs.reshape(-1, obs.shape[-1])
        starts = episode_starts(batch, episode_start)
        if self._reset is not None and starts.all():
            self._call(self._reset)
            self._steps = 0
        try:
            if self.batched:
                actions, state = self._act(batch, state, episode_start, deterministic, len(batch))
            else:
                rows = [self._act(row, state, None if episode_start is None else starts[i : i + 1], deterministic,
                                  None)[0] for i, row in enumerate(batch)]  # fmt: skip
                actions = np.stack(rows) if rows else np.zeros((0, 6), np.float32)
        finally:
            self._steps += 1
        return (actions[0] if single else actions), state

    def _call(self, fn, *args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (PolicyActionError, PolicyFailure):
            raise
        except Exception as err:
            raise PolicyFailure(f"policy {self.label!r} raised {type(err).__name__}: {err}") from err

    def _act(self, obs: np.ndarray, state, episode_start, deterministic: bool, n: int | None):
        """One call of the policy: on a batch (n rows) or, with n None, on one observation."""
        if self.kind == "module":
            import torch

            with torch.no_grad():
                out = self._call(self.policy, torch.as_tensor(obs if n is not None else obs[None]))
            action = out.detach().cpu().numpy() if hasattr(out, "detach") else out
            if n is None and isinstance(action, np.ndarray) and action.ndim == 2:
                action = action[0]  # the one row of the batch of one it was called on
        elif self.kind == "predict":
            result = self._call(self.policy.predict, obs, state=state, episode_start=episode_start,
                                deterministic=deterministic)  # fmt: skip
            action, state = result if isinstance(result, tuple) and len(result) == 2 else (result, state)
        else:
            action = self._call(self.policy, obs)
        return self.check(action, (n, 6) if n is not None else (6,)), state

    def check(self, action, expected: tuple) -> np.ndarray:
        """``action`` as float32 of shape ``expected``, or ``PolicyActionError`` naming the policy and the step.

        Raises:
            PolicyActionError: ``action`` is no array of real numbers (a dict, a string, a list of arrays, an
                ``(action, state)`` tuple from a callable, ...), or of another shape, or not finite.
        """
        if hasattr(action, "detach") and hasattr(action, "cpu"):  # a tensor: numpy refuses one that needs grad
            action = action.detach().cpu().numpy()
        if len(expected) == 2 and _rows(action, expected[1]):  # a batched policy's list of one action a row
            action = np.stack([np.asarray(row.detach().cpu() if hasattr(row, "detach") else row) for row in action])
        if not _array_like(action):
            raise PolicyActionError(f"policy {self._name}: returned {describe_value(action)}, expected an action "
                                    f"array of shape {expected}{self._hint(action)}")  # fmt: skip
        a = np.asarray(action)
        if a.dtype.kind not in "fiu":
            raise PolicyActionError(f"policy {self._name}: returned {describe_value(action)}, expected an action "
                                    f"array of real numbers of shape {expected}")  # fmt: skip
        if expected == (6,) and a.shape in ((1, 6),):
            a = a.reshape(6)
        if a.shape != expected:
            raise PolicyActionError(f"policy {self._name}: action of shape {a.shape}, expected {expected}"
                                    + ("" if self.batched or expected == (6,) else " (one row per observation)"))
        if not np.all(np.isfinite(a)):
            rows = np.flatnonzero(~np.isfinite(a.reshape(-1, 6)).all(axis=1))
            raise PolicyActionError(
                f"policy {self._name}: non-finite action at step {self._steps} of its episode"
                + (f" (rows {rows.tolist()} of the batch)" if a.ndim == 2 else "") + f": {a.reshape(-1, 6)[rows[0]]}"
            )
        return a.astype(np.float32, copy=False)

    def _hint(self, action) -> str:
        """What to do instead, for the mistake an ``(action, state)`` pair from a callable or module is."""
        if isinstance(action, tuple) and len(action) == 2 and self.kind != "predict":
            return (" (an (action, state) pair is what SB3's predict returns: a callable or module returns the "
                    "action alone; give an object with predict(observation, state, ...) to keep a state)")  # fmt: skip
        return ""

    def __repr__(self) -> str:
        return f"UserPolicy({self.label!r}, {self.kind}, batched={self.batched})"


def _number(value) -> bool:
    """Whether ``value`` is one real number: a Python or numpy scalar, or a 0-d array or tensor."""
    if isinstance(value, numbers.Real):
        return True
    return hasattr(value, "__array__") and tuple(getattr(value, "shape", (None,))) == ()


def _array_like(value) -> bool:
    """Whether ``value`` reads as a numeric array: an array or tensor, or (nested) lists and tuples of numbers.

    A list or tuple holding arrays is not: it is a policy's mistake more often than an action (a pair of
    ``(action, state)``, one array per joint), and numpy would refuse it with a message about sequences.
    """
    if isinstance(value, (str, bytes, dict)):
        return False
    if isinstance(value, (list, tuple)):
        return all(_number(v) or (isinstance(v, (list, tuple)) and _array_like(v)) for v in value)
    return hasattr(value, "__array__") or isinstance(value, numbers.Real)


def _rows(value, width: int) -> bool:
    """Whether ``value`` is a list or tuple of actions (arrays or tensors of shape (width,)): a batch's rows."""
    return (isinstance(value, (list, tuple)) and len(value) > 0
            and all(hasattr(v, "__array__") and tuple(getattr(v, "shape", ())) == (width,) for v in value))


def describe_value(value) -> str:
    """What a policy returned, for an error: its type, and its shape and dtype, length or keys where it has them."""
    name = type(value).__name__
    kind = f"{'an' if name[:1].lower() in 'aeiou' or name == 'ndarray' else 'a'} {name}"  # "an ndarray" is said
    if hasattr(value, "shape") and hasattr(value, "dtype"):
        return f"{kind} of shape {tuple(value.shape)} and dtype {value.dtype}"
    if isinstance(value, (list, tuple)):
        items = ", ".join(describe_value(v) if not _number(v) else type(v).__name__ for v in value[:3])
        more = ", ..." if len(value) > 3 else ""
        return f"{kind} of {len(value)} item{'s' if len(value) != 1 else ''} ({items}{more})"
    if isinstance(value, dict):
        return f"a dict with keys {list(value)[:6]}"
    if isinstance(value, (str, bytes)):
        text = repr(value)
        return f"{kind} ({text[:40]}{'...' if len(text) > 40 else ''})"
    return kind if value is not None else "None"


def _is_sb3(policy) -> bool:
    try:
        from stable_baselines3.common.base_class import BaseAlgorithm
    except ImportError:  # pragma: no cover
        return False
    return isinstance(policy, BaseAlgorithm)


def user_policy(policy, label: str | None = None) -> UserPolicy:
    """``policy`` as a ``UserPolicy`` (itself if it is one), labelled ``label``, its ``label``, or its type's name."""
    if isinstance(policy, UserPolicy):
        return policy
    label = label or getattr(policy, "label", None) or type(policy).__name__
    return UserPolicy(policy, label)


def is_batchable(policy) -> bool:
    """Whether the batched suite path may run ``policy`` (every reference at once): not a stateful, unbatched one."""
    return not (isinstance(policy, UserPolicy) and policy.stateful and not policy.batched)
