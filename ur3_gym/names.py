"""The names a user gives (env ids, env keyword arguments, backends, policies), checked against what exists.

Library code and the command-line tools share these; the tools' own helpers (argument parsing, one-line
errors, exit statuses) stay in ``ur3_gym.cliutil``, which re-exports everything here, so that no library
module imports the command-line layer.

* ``did_you_mean``: the close matches of a misspelt name, for an error message;
* ``check_env_id``, ``env_parameters``, ``check_env_kwargs``, ``resolved_env_kwargs``: an env id and its
  keyword arguments, as ``gym.make`` takes them;
* ``SIMS`` and ``resolve_sim``: the backends and the two ways of naming one (``--sim X``, ``sim=X``);
* ``portable_path``: how a result file names a path (relative to the current folder, where it lies under it).
"""

from __future__ import annotations

import difflib
import importlib.metadata
import inspect
import pathlib
import typing
from collections.abc import Iterable, Sequence

import gymnasium as gym

import ur3_gym

__all__ = [
    "SIMS",
    "check_env_id",
    "check_env_kwargs",
    "did_you_mean",
    "env_parameters",
    "portable_path",
    "resolve_sim",
    "resolved_env_kwargs",
]

from ur3_gym.sim import SIMS  # noqa: E402  (the backends are named by their registry)
from ur3_gym.threads import torch_threads  # noqa: E402


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """`` Did you mean A, B?`` for the choices closest to ``word``, or an empty string."""
    close = difflib.get_close_matches(str(word), list(choices), n=3, cutoff=0.4)
    return f" Did you mean {', '.join(close)}?" if close else ""


def versions(distributions: Iterable[str] = ()) -> dict[str, str | int | None]:
    """The version of ur3_gym and of each installed distribution named (None where it is not installed).

    What every result file records of the software that made it (evaluations, datasets, runs), with the torch
    thread count the process asks for (``torch_threads``, ``ur3_gym.threads``): it changes a training run's floats
    and an agent's step time.
    """
    out: dict[str, str | int | None] = {"ur3_gym": ur3_gym.__version__}
    for dist in distributions:
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = None
    out["torch_threads"] = torch_threads()
    return out


def portable_path(path: str | pathlib.Path) -> str:
    """``path`` as a result file stores it: relative to the current folder when it lies under it.

    A file that a repository keeps must not name one machine's folders, so the scripts that write results (the
    leaderboard, the ablation) store run folders relative to where they ran (the repository root), in POSIX
    form; a path outside it is kept as given.
    """
    path = pathlib.Path(path)
    try:
        return path.resolve().relative_to(pathlib.Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(path)


def check_env_id(env_id: str) -> None:
    """Raise ValueError, naming the closest registered ids, unless ``env_id`` is registered with Gymnasium."""
    if env_id not in gym.registry:
        raise ValueError(
            f"env {env_id!r}: not registered; expected one of {list(ur3_gym.ENV_IDS)}."
            + did_you_mean(env_id, ur3_gym.ENV_IDS)
        )


def env_parameters(env_id: str) -> dict[str, inspect.Parameter]:
    """The keyword arguments of ``env_id``'s class, by name, with their annotations resolved to types.

    The class comes from the registry entry point; ``gym.make``'s registry ``kwargs`` are not parameters
    the user chooses and are left in.
    """
    check_env_id(env_id)
    entry = gym.registry[env_id].entry_point
    creator = gym.envs.registration.load_env_creator(entry) if isinstance(entry, str) else entry
    init = creator.__init__ if inspect.isclass(creator) else creator
    try:
        hints = typing.get_type_hints(init)
    except (NameError, TypeError):  # an annotation that does not resolve: fall back to the defaults' types
        hints = {}
    params = {}
    for name, p in inspect.signature(init).parameters.items():
        if name == "self" or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        params[name] = p.replace(annotation=hints.get(name, p.annotation))
    return params


def parameters_of(env_ids: Sequence[str] | str | None) -> tuple[list[str], dict[str, inspect.Parameter]]:
    """The ids asked for (default every id of ``ur3_gym.ENV_IDS``) and the union of their parameters."""
    ids = [env_ids] if isinstance(env_ids, str) else list(env_ids or ur3_gym.ENV_IDS)
    params: dict[str, inspect.Parameter] = {}
    for env_id in ids:
        params.update(env_parameters(env_id))
    return ids, params


def unknown_kwarg_error(name: str, ids: list[str], params: dict) -> ValueError:
    """The error for a keyword argument ``name`` that none of the envs ``ids`` takes, with its close matches."""
    where = ids[0] if len(ids) == 1 else ", ".join(ids)
    return ValueError(
        f"--env-kwargs: {where} has no argument {name!r}; expected one of {list(params)}.{did_you_mean(name, params)}"
    )


def check_env_kwargs(env_ids: Sequence[str] | str, kwargs: dict) -> None:
    """Raise ValueError, with the close matches, for a key of ``kwargs`` that no env in ``env_ids`` takes."""
    ids, params = parameters_of(env_ids)
    for key in kwargs:
        if key not in params:
            raise unknown_kwarg_error(key, ids, params)


def resolved_env_kwargs(env_id: str, kwargs: dict) -> dict:
    """Every keyword argument of ``env_id`` as ``gym.make(env_id, **kwargs)`` gets it (defaults filled in).

    Tuples become lists, so that the result is JSON (and YAML) as it stands.
    """
    params = env_parameters(env_id)
    out = {name: p.default for name, p in params.items() if p.default is not inspect.Parameter.empty}
    out.update(gym.registry[env_id].kwargs or {})
    out.update(kwargs)
    return {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}


def resolve_sim(cli_sims: Sequence[str] | None, env_kwargs: dict) -> tuple[str, ...] | None:
    """Join the two ways of naming the backend (``--sim X`` and ``--env-kwargs sim=X``) into one.

    Args:
        cli_sims: The ``--sim`` values (None or empty when not given).
        env_kwargs: Parsed ``--env-kwargs``; its ``sim`` entry is removed.

    Returns:
        The backends, or None when neither form named one.

    Raises:
        ValueError: The two forms disagree, or an unknown backend.
    """
    from_kwargs = env_kwargs.pop("sim", None)
    sims = tuple(cli_sims or ())
    if from_kwargs is not None:
        if sims and sims != (from_kwargs,):
            raise ValueError(
                f"backend named twice and differently: --sim {' '.join(sims)} and --env-kwargs sim={from_kwargs}"
            )
        sims = (from_kwargs,)
    for sim in sims:
        if sim not in SIMS:
            raise ValueError(f"sim {sim!r}: expected one of {list(SIMS)}.{did_you_mean(sim, SIMS)}")
    return sims or None
