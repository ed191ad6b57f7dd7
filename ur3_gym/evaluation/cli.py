"""The command line of ``baselines/evaluate.py`` and ``ur3-gym-evaluate``."""

from __future__ import annotations

import argparse
import pathlib
import stat

import numpy as np

import ur3_gym
from ur3_gym.cliutil import (
    SIMS,
    ArgumentParser,
    ListAction,
    add_realism_argument,
    apply_realism,
    parse_env_kwargs,
    positive_int,
    resolve_sim,
    run_command,
)
from ur3_gym.controllers import controller_spec_forms
from ur3_gym.evaluation.config import EvaluationConfig, check_reference
from ur3_gym.evaluation.parallel import default_workers
from ur3_gym.evaluation.runner import evaluate
from ur3_gym.evaluation.tables import markdown_table
from ur3_gym.policies.algorithms import MODEL_ALGORITHMS
from ur3_gym.suites import SUITE_SIZES, SUITES

__all__ = ["build_parser", "load_reference", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of ``baselines/evaluate.py`` and ``ur3-gym-evaluate``."""
    d = EvaluationConfig()  # the defaults, written once there
    p = ArgumentParser(
        prog="evaluate.py",
        description="Evaluate classical controllers and trained agents on the ur3_gym tracking tasks. "
        "With no arguments: every built-in controller on every registered task, both backends, fixed references.",
        epilog="Model files: a stable-baselines3 zip is partly a pickle (SB3 saves some of a model's attributes "
        "with cloudpickle), and loading one can run any code it holds: load only model files you trust. "
        "Reference files (--reference) are read without pickle.",
    )
    p.add_argument(
        "--env",
        action=ListAction, nargs="+",
        dest="envs",
        metavar="ID",
        help=f"task id (repeatable); default all of {list(ur3_gym.ENV_IDS)}",
    )
    p.add_argument("--policy", action=ListAction, nargs="+", dest="policies", metavar="SPEC",
                   help=f"a built-in controller, arguments optional ({', '.join(controller_spec_forms())}) or "
                   f"a model saved by train.py ({', '.join(f'{a}:PATH.zip' for a in MODEL_ALGORITHMS)}), "
                   "python:package.module:attribute[:key=value,...] (a factory called with the env: runs that "
                   "module's code), onnx:PATH.onnx or torchscript:PATH.pt (data: no pickle), or an installed "
                   "plugin's controller; repeatable; a model zip is partly a pickle: load only files you trust; "
                   "default the built-ins")  # fmt: skip
    p.add_argument("--episodes", type=positive_int, default=d.episodes,
                   help=f"episodes per combination (default {d.episodes})")  # fmt: skip
    p.add_argument("--seed", type=int, default=d.seed, help=f"seed of the first episode (default {d.seed})")
    p.add_argument(
        "--sim",
        action=ListAction, nargs="+",
        dest="sims",
        choices=SIMS,
        help="backend (repeatable; the same as --env-kwargs sim=NAME); default both",
    )
    p.add_argument("--env-kwargs", action=ListAction, nargs="*", default=[], metavar="KEY=VALUE",
                   help="gym.make arguments, typed by the env signature (randomize=true, duration=2)")  # fmt: skip
    add_realism_argument(p)
    p.add_argument("--reference", metavar="FILE.npy", default=None,
                   help="(n_steps + 1, 4, 4) array of desired flange poses (DH base frame, at the control instants) "
                   "given to every reset as options={'reference': poses}; read without pickle")  # fmt: skip
    p.add_argument("--suite", action=ListAction, nargs="+", dest="suites", choices=SUITES,
                   help="reference suite (repeatable): fixed (the env's own references, --episodes of them; the "
                   "default), validation, test, near-singular-validation or near-singular-test (held-out "
                   "references, ur3_gym.suites, one episode each)")  # fmt: skip
    p.add_argument("--suite-size", type=positive_int, default=None, metavar="K",
                   help="the first K references of each held-out suite (default all: "
                   f"{', '.join(f'{n} {k}' for n, k in SUITE_SIZES.items())})")  # fmt: skip
    p.add_argument("--out", default=d.out,
                   help=f"output folder (default {d.out}), checked before any work; an earlier "
                   "evaluation's files there are replaced, other files stay")  # fmt: skip
    p.add_argument("--overwrite", action="store_true",
                   help="write into --out even when it is another tool's folder (a train.py run, a sweep, a "
                   "leaderboard), adding the evaluation's files to its own")  # fmt: skip
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--workers", type=positive_int, default=None, metavar="N",
                   help=f"worker processes for the PyBullet episodes (default the cores, {default_workers()} "
                   "here; 1: in this process)")  # fmt: skip
    p.add_argument("--no-batch", action="store_true",
                   help="run a kinematic suite episode by episode instead of as one batch of the native vector "
                   "env (the same records, slower)")  # fmt: skip
    return p


_NPY_MAGIC = b"\x93NUMPY"  # the first bytes of every .npy file (numpy.lib.format)


def load_reference(path: str | pathlib.Path) -> np.ndarray:
    """The (n_steps + 1, 4, 4) poses in a ``.npy`` file, read without pickle; ValueError naming ``--reference``.

    The file is read with ``allow_pickle=False``: a ``.npy`` of Python objects is a pickle, which would run
    code while loading, so it is refused, not loaded.

    Args:
        path: The ``.npy`` file.

    Returns:
        The poses as a float array.

    Raises:
        ValueError: The file cannot be reached or read (the OS's reason), is not a ``.npy`` file, holds no
            numbers (Python objects, strings, booleans, complex numbers, records) or not an (n, 4, 4) array.
    """
    where = f"--reference {str(path)!r}"
    path = pathlib.Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise ValueError(f"{where}: no such file") from None
    except OSError as err:
        raise ValueError(f"{where}: cannot reach it ({err.strerror or err})") from None
    if stat.S_ISDIR(mode):
        raise ValueError(f"{where}: is a folder, expected a .npy file")
    if not stat.S_ISREG(mode):  # a pipe or a device would block or never end
        raise ValueError(f"{where}: not a regular file, expected a .npy file")
    try:
        with path.open("rb") as f:
            header = f.read(len(_NPY_MAGIC))
            f.seek(0)
            poses = np.load(f, allow_pickle=False) if header == _NPY_MAGIC else None
    except OSError as err:
        raise ValueError(f"{where}: cannot read it ({err.strerror or err})") from None
    except ValueError as err:
        if "allow_pickle" in str(err):  # numpy's words for an array of Python objects
            raise ValueError(f"{where}: holds Python objects (a pickle), not numbers; reference files are "
                             "read without pickle: save a float array") from None  # fmt: skip
        raise ValueError(f"{where}: not a readable .npy array ({err})") from None
    if poses is None:  # a text file, a .npz archive, a pickle: numpy would try to unpickle what is not .npy
        raise ValueError(f"{where}: not a .npy file (it does not start with NumPy's header); save the poses "
                         "with numpy.save")  # fmt: skip
    try:
        return check_reference(poses)
    except ValueError as err:
        raise ValueError(f"{where}: {str(err).removeprefix('reference: ')}") from None


def _run(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    env_ids = args.envs or list(ur3_gym.ENV_IDS)
    env_kwargs = apply_realism(args.realism, parse_env_kwargs(args.env_kwargs, env_ids))
    sims = resolve_sim(args.sims, env_kwargs)
    reference = load_reference(args.reference) if args.reference else None
    d = EvaluationConfig()
    config = EvaluationConfig(
        env_ids=env_ids,
        policies=args.policies or d.policies,
        episodes=args.episodes,
        seed=args.seed,
        sims=sims,
        env_kwargs=env_kwargs,
        out=args.out,
        plots=not args.no_plots,
        reference=reference,
        reference_label=args.reference,
        suites=args.suites or d.suites,
        suite_size=args.suite_size,
        overwrite=args.overwrite,
        batch=not args.no_batch,
        workers=args.workers,
    )
    records = evaluate(config)
    print(markdown_table(records))
    print(f"wrote {args.out}/summary.json, episodes.csv, results.md, steps/{'' if args.no_plots else ', plots/'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: one ``error: ...`` line and a non-zero status on failure.

    Args:
        argv: Arguments (default ``sys.argv[1:]``).

    Returns:
        The exit status: 0, 1 (a failure of the work), 2 (bad input) or 130 (Ctrl-C).
    """
    return run_command(lambda: _run(argv))
