"""The command line of ``train.py`` and ``ur3-gym-train``."""

from __future__ import annotations

import argparse
import pathlib
import shlex
import sys

import ur3_gym
from ur3_gym.algorithms import ALGORITHMS, IMITATION_ALGORITHMS, check_algorithm
from ur3_gym.cliutil import (
    SIMS,
    ArgumentParser,
    check_env_id,
    format_env_kwargs,
    parse_env_kwargs,
    positive_int,
    resolve_sim,
    run_command,
)
from ur3_gym.training.imitation import add_imitation_arguments, run_imitation
from ur3_gym.training.run import DEFAULT_CONFIG, draw_seed, run_folder_for_resume, train
from ur3_gym.training.vec import VEC_KINDS

__all__ = ["build_parser", "evaluate_command", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of ``train.py`` and ``ur3-gym-train``."""
    p = ArgumentParser(prog="train.py", description="Train an SB3 agent on a ur3_gym tracking task.")
    p.add_argument("--algo", default="ppo", help=f"one of {list(ALGORITHMS + IMITATION_ALGORITHMS)} (default ppo; "
                   "bc and dagger: imitation students, see the imitation flags)")  # fmt: skip
    p.add_argument("--env", default="UR3LineTracking-v0", help=f"one of {list(ur3_gym.ENV_IDS)}")
    p.add_argument("--sim", choices=SIMS, default=None, help="backend (the same as --env-kwargs sim=NAME)")
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE",
                   help="gym.make arguments, typed by the env signature (sim=kinematic, duration=2)")  # fmt: skip
    p.add_argument("--timesteps", type=positive_int, default=None, help="training budget (default: the config's)")
    p.add_argument("--seed", type=int, default=0, help="seed; negative draws one and prints it")
    p.add_argument("--n-envs", type=positive_int, default=None, help="parallel environments (default: the config's)")
    p.add_argument("--vec", choices=VEC_KINDS, default=None,
                   help="how the environments are vectorised: native (ur3_gym.vector's batched env, the default for "
                   "the kinematic backend, with the config's large-batch 'native' settings), subproc (one process "
                   "each, the default for PyBullet) or dummy (one process)")  # fmt: skip
    p.add_argument("--residual", default=None, metavar="SPEC",
                   help="train a residual agent on this built-in controller (e.g. clik-dls:gain=10,damping=0.05): the "
                   "env receives clip(base + scale * action, -1, 1); saved with the model")  # fmt: skip
    p.add_argument("--residual-scale", type=float, default=None, metavar="S",
                   help="factor of the agent's action in a residual agent (default 0.1)")  # fmt: skip
    p.add_argument("--config", default=str(DEFAULT_CONFIG), help="hyperparameter YAML keyed by env id")
    p.add_argument("--out", default=None,
                   help="run folder, new or empty (default runs/ALGO_ENV_sSEED, or the --resume run)")  # fmt: skip
    p.add_argument("--resume", default=None, help="run folder or checkpoint .zip to continue from")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier run in --out")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    add_imitation_arguments(p)
    return p


def evaluate_command(algo: str, env_id: str, env_kwargs: dict, model: pathlib.Path, run_dir: pathlib.Path) -> str:
    """The ``evaluate.py`` command that scores ``model`` on the task and backend it was trained on.

    It writes into ``RUN/evaluation``, a folder of its own, not the main job's ``results/evaluation``.
    """
    kwargs = dict(env_kwargs)
    sim = kwargs.pop("sim", "pybullet")
    argv = ["python", "baselines/evaluate.py", "--env", env_id, "--sim", sim, "--policy", f"{algo}:{model}"]
    if kwargs:
        argv += ["--env-kwargs", *format_env_kwargs(kwargs)]
    return shlex.join([*argv, "--out", str(run_dir / "evaluation")])


def _run(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    check_algorithm(args.algo, imitation=True)
    check_env_id(args.env)
    env_kwargs = parse_env_kwargs(args.env_kwargs, args.env)
    sims = resolve_sim([args.sim] if args.sim else None, env_kwargs)
    if sims:
        env_kwargs = {"sim": sims[0], **env_kwargs}
    if args.residual_scale is not None and not args.residual:
        raise ValueError("--residual-scale: only with --residual SPEC")
    seed = args.seed
    if seed < 0:
        seed = draw_seed()
        print(f"seed: drew {seed}", flush=True)
    if args.out:
        out = pathlib.Path(args.out)
    elif args.resume:
        out = run_folder_for_resume(args.resume)
    else:
        out = pathlib.Path("runs") / f"{args.algo}_{args.env}_s{seed}"
    command = shlex.join([sys.executable, *(sys.argv if argv is None else ["train.py", *argv])])
    try:
        if args.algo in IMITATION_ALGORITHMS:  # a student: ur3_gym.training.imitation's run
            final = run_imitation(args, env_kwargs, seed, out, command)
        else:
            final = train(algo=args.algo, env_id=args.env, out=out, timesteps=args.timesteps, seed=seed,
                          n_envs=args.n_envs, env_kwargs=env_kwargs, config=args.config, resume=args.resume,
                          progress_bar=not args.no_progress, command=command, overwrite=args.overwrite,
                          vec=args.vec, residual=args.residual,
                          residual_scale=0.1 if args.residual_scale is None else args.residual_scale)  # fmt: skip
    except KeyboardInterrupt:
        print(f"interrupted: saved {out / 'final_model.zip'}; continue with --resume {out}", file=sys.stderr)
        return 130
    print(f"saved {final}; evaluate with: {evaluate_command(args.algo, args.env, env_kwargs, final, out)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: one ``error: ...`` line and a non-zero status on failure.

    Args:
        argv: Arguments (default ``sys.argv[1:]``).

    Returns:
        The exit status: 0, 1 (a failure of the work), 2 (bad input) or 130 (Ctrl-C; the model is saved).
    """
    return run_command(lambda: _run(argv))
