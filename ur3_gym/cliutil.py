"""What the two command-line tools (``evaluate.py``, ``train.py``) share: one language, one line per failure.

The design behind it: ``docs/design.md``, section ``ur3_gym.cliutil``.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import ctypes
import inspect
import os
import sys
import types
import typing
from collections.abc import Callable, Sequence

from ur3_gym.errors import PolicyFailure

# Re-exported: the names' checks live in ur3_gym.names, so that library modules get them without importing this
# command-line module.
from ur3_gym.names import (
    SIMS,
    check_env_id,
    check_env_kwargs,
    did_you_mean,
    env_parameters,
    parameters_of,
    portable_path,
    resolve_sim,
    resolved_env_kwargs,
    unknown_kwarg_error,
)
from ur3_gym.sim import prepare as prepare_backends

__all__ = [
    "ListAction",
    "SIMS",
    "ArgumentParser",
    "check_env_id",
    "check_env_kwargs",
    "add_realism_argument",
    "apply_realism",
    "did_you_mean",
    "env_parameters",
    "error_line",
    "format_env_kwargs",
    "parse_env_kwargs",
    "portable_path",
    "positive_int",
    "quiet_native_stdout",
    "resolve_sim",
    "resolved_env_kwargs",
    "run_command",
]

_TRUE, _FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


# ------------------------------------------------------------------------------------------- env kwargs


def _type_name(annotation) -> str:
    if annotation is bool:
        return "bool (true/false, 1/0, yes/no)"
    if annotation is type(None):
        return "None"
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(annotation))
    if typing.get_origin(annotation) is tuple:
        return "tuple of " + ", ".join(_type_name(a) for a in typing.get_args(annotation) if a is not Ellipsis)
    return getattr(annotation, "__name__", str(annotation))


def _convert(text: str, annotation):
    """``text`` as a value of ``annotation``; raises ValueError when it is not one."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        return _convert_union(text, typing.get_args(annotation))
    if origin is tuple or annotation is tuple:
        return _convert_tuple(text, typing.get_args(annotation))
    if annotation is bool:
        if text.lower() in _TRUE + _FALSE:
            return text.lower() in _TRUE
        raise ValueError
    if annotation is int:
        return int(text)
    if annotation is float:
        return float(text)
    if annotation is str:
        value = _literal(text)
        return value if isinstance(value, str) else text
    if annotation is type(None):
        if text.lower() in ("none", "null"):
            return None
        raise ValueError
    return _literal(text)  # unannotated: a Python literal, or else the bare word


def _convert_union(text: str, options: tuple):
    if type(None) in options and text.lower() in ("none", "null"):
        return None
    for option in options:
        if option is not type(None):
            with contextlib.suppress(ValueError):
                return _convert(text, option)
    raise ValueError


def _convert_tuple(text: str, args: tuple) -> tuple:
    value = _literal(text)
    items = list(value) if isinstance(value, (tuple, list)) else text.strip("()[] ").split(",")
    if len(args) == 2 and args[1] is Ellipsis:
        args = (args[0],) * len(items)
    elif not args:
        args = (inspect.Parameter.empty,) * len(items)
    if len(items) != len(args):
        raise ValueError
    return tuple(_convert(str(v).strip(), kind) for v, kind in zip(items, args, strict=True))


def _literal(text: str):
    try:
        return ast.literal_eval(text)  # numbers, True/False/None, tuples, quoted strings; never code
    except (ValueError, SyntaxError):
        return text


def parse_env_kwargs(items: Sequence[str], env_ids: Sequence[str] | str | None = None) -> dict:
    """``["key=value", ...]`` -> keyword arguments, each value read as the type of ``key`` in the env's signature.

    Types come from the annotations of the env class (resolved from the registry entry point): ``bool``
    takes true/false/1/0/yes/no/on/off (any case), ``int`` and ``float`` numbers, ``str`` the text (quotes
    optional), ``None`` the word none/null, tuples ``480,360`` or ``(480, 360)``. An unannotated argument
    takes a Python literal or else the bare word.

    Args:
        items: ``key=value`` strings.
        env_ids: The environment id(s) the kwargs are for; default every id in ``ur3_gym.ENV_IDS``.

    Returns:
        The keyword arguments.

    Raises:
        ValueError: Not ``key=value``, unknown key (with close matches) or a value not of the expected type.
    """
    ids, params = parameters_of(env_ids)
    kwargs = {}
    for item in items:
        key, eq, text = item.partition("=")
        if not eq or not key.isidentifier():
            raise ValueError(f"--env-kwargs: expected key=value, got {item!r}")
        if key not in params:
            raise unknown_kwarg_error(key, ids, params)
        annotation = params[key].annotation
        if annotation is inspect.Parameter.empty and params[key].default not in (None, inspect.Parameter.empty):
            annotation = type(params[key].default)
        try:
            kwargs[key] = _convert(text, annotation)
        except ValueError:
            raise ValueError(f"--env-kwargs: {key}={text}: expected {_type_name(annotation)}") from None
    return kwargs


def format_env_kwargs(kwargs: dict) -> list[str]:
    """``key=value`` strings that ``parse_env_kwargs`` reads back into ``kwargs``."""
    items = []
    for key, value in kwargs.items():
        if isinstance(value, (tuple, list)):
            text = ",".join(str(v) for v in value)
        else:
            text = str(value)
        items.append(f"{key}={text}")
    return items


# ------------------------------------------------------------------------------------------- the command line


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose usage errors are one ``error: ...`` line on stderr (exit status 2)."""

    def error(self, message: str) -> typing.NoReturn:
        """Print ``error: MESSAGE (see --help)`` and exit with status 2."""
        self.exit(2, f"error: {message} (see {self.prog} --help)\n")


class ListAction(argparse.Action):
    """A flag of several values, given either way: ``--env A B`` and ``--env A --env B`` (both give ``[A, B]``).

    Every command line of the project takes its lists so (``nargs="+"`` or ``"*"`` with this action). The first
    use of the flag replaces its default; later uses extend the list (argparse's own ``extend`` would add to the
    default, and a plain ``nargs="+"`` keeps only the last use).
    """

    def __init__(self, option_strings, dest, nargs="+", **kwargs) -> None:
        if nargs not in ("+", "*"):
            raise ValueError(f"ListAction {dest!r}: expected nargs '+' or '*', got {nargs!r}")
        super().__init__(option_strings, dest, nargs=nargs, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        """Extend the values given so far (the default is not one of them)."""
        current = getattr(namespace, self.dest, None)
        first = current is None or current is self.default
        setattr(namespace, self.dest, [*([] if first else current), *values])


def add_realism_argument(parser: argparse.ArgumentParser) -> None:
    """``--realism SPEC``: the env's ``realism`` (a preset, ``typical,action_delay=0.02`` or fields)."""
    parser.add_argument(
        "--realism", default=None, metavar="SPEC",
        help="the real arm's imperfections (ur3_gym.realism): a preset (ideal, typical), preset,field=value,... "
        "or field=value,...; the same as --env-kwargs realism=SPEC",
    )  # fmt: skip


def apply_realism(realism: str | None, env_kwargs: dict) -> dict:
    """``env_kwargs`` with ``--realism``'s value checked and set (one of the two ways to give it, not both).

    Raises:
        ValueError: Both ``--realism`` and ``--env-kwargs realism=...``, or a bad spec (naming the field).
    """
    if realism is None:
        return env_kwargs
    if "realism" in env_kwargs:
        raise ValueError("--realism: given twice (also as --env-kwargs realism=...); give it once")
    from ur3_gym.realism import parse_realism

    try:
        parse_realism(realism)
    except (TypeError, ValueError) as err:
        raise ValueError(f"--realism {realism}: {err}") from None
    return {**env_kwargs, "realism": realism}


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def error_line(err: BaseException) -> str:
    """The message of ``err`` as one line, without a leading ``Error:`` (stable-baselines3 adds one)."""
    text = " ".join(str(err).split()) or type(err).__name__
    for prefix in ("Error: ", "error: "):
        text = text.removeprefix(prefix)
    return text


def _libc_fflush() -> Callable[[], None]:
    try:
        libc = ctypes.CDLL(None)
        flush = libc.fflush
    except (OSError, AttributeError, TypeError):  # no C library to flush (Windows): the streams are unbuffered
        return lambda: None
    return lambda: flush(None)


@contextlib.contextmanager
def quiet_native_stdout():
    """Keep PyBullet's native output off the command's output; Python's ``print`` still goes through.

    The backends' per-process preparation runs first (``ur3_gym.sim.prepare``: what an engine prints when it
    is imported stays off the command's stderr); PyBullet's C code prints its messages (``b3Printf`` warnings,
    e.g. of a URDF) to fd 1 through C's buffered stdio. (The ``argv[0]=`` line that every ``BulletClient``
    printed is gone at its source: ``ur3_gym.sim.bullet`` connects without an options string, in every
    process.) While this is active, fd 1 points at the null device and ``sys.stdout`` writes to a duplicate of
    the original fd 1, so the command's own output is intact; subprocesses (SubprocVecEnv workers) inherit the
    null fd 1. C's buffers are flushed into the null device before fd 1 is restored.

    fd 1 is left alone when ``sys.stdout`` is not the process's own stdout (e.g. under pytest's capture).
    """
    prepare_backends()
    try:
        own = sys.stdout is sys.__stdout__ and sys.stdout.fileno() == 1
    except (AttributeError, OSError, ValueError):
        own = False
    if not own:
        yield
        return
    fflush = _libc_fflush()
    original = sys.stdout
    original.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)
    sys.stdout = open(saved, "w", buffering=1, encoding=original.encoding, errors=original.errors, closefd=False)
    try:
        yield
    finally:
        sys.stdout.flush()
        fflush()
        os.dup2(saved, 1)
        sys.stdout.close()
        os.close(saved)
        sys.stdout = original


def run_command(work: Callable[[], int]) -> int:
    """Run a command's ``work`` and return its exit status, every expected failure as one ``error:`` line.

    ValueError (bad input: a value, a file's content) gives status 2; ImportError and OSError (a missing
    dependency, an unreadable file) give 1; Ctrl-C gives 130. Anything else is a bug and keeps its traceback.
    """
    with quiet_native_stdout():
        try:
            return work()
        except ValueError as err:
            print(f"error: {error_line(err)}", file=sys.stderr)
            return 2
        except PolicyFailure as err:  # a user's policy raised: its label and where; the work failed
            print(f"error: {error_line(err)}", file=sys.stderr)
            return 1
        except (ImportError, OSError) as err:
            print(f"error: {error_line(err)}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print("error: interrupted", file=sys.stderr)
            return 130
