"""The command line of ``train.py`` and ``ur3-gym-train``."""

from __future__ import annotations

import argparse
import pathlib
import shlex
import signal
import sys
import threading

import ur3_gym
from ur3_gym.cliutil import (
    SIMS,
    ArgumentParser,
    ListAction,
    add_realism_argument,
    apply_realism,
    check_env_id,
    format_env_kwargs,
    parse_env_kwargs,
    positive_int,
    resolve_sim,
    run_command,
)
from ur3_gym.controllers import controller_spec_forms
from ur3_gym.imitation.teachers import PRIVILEGED_TEACHERS
from ur3_gym.policies.algorithms import ACTIVATIONS, ALGORITHMS, IMITATION_ALGORITHMS, check_algorithm
from ur3_gym.records import RunFolder
from ur3_gym.sim import DEFAULT_BACKEND
from ur3_gym.suites import VALIDATION_SUITES
from ur3_gym.training.config import parse_overrides
from ur3_gym.training.plan import (
    DEFAULT_CONFIG,
    DEFAULT_RESIDUAL_SCALE,
    DEFAULT_SEED,
    TrainConfig,
    draw_seed,
    read_run_config,
    run_folder_for_resume,
)
from ur3_gym.training.run import train
from ur3_gym.training.students import ImitationSettings, run_imitation
from ur3_gym.training.vec import VEC_KINDS

__all__ = ["FLAG_FAMILIES", "build_parser", "check_flags", "evaluate_command", "main"]

# Which algorithm families use each flag (argparse's dest -> families: "rl" is ppo, sac and td3; "bc" and "dagger"
# are the students). A flag missing here is every family's (--algo, --env, --sim, --env-kwargs, --realism, --seed,
# --n-envs, --out, --overwrite). Given to a family that does not use it, a flag is refused, never ignored.
_RL, _STUDENTS = frozenset({"rl"}), frozenset({"bc", "dagger"})
FLAG_FAMILIES: dict[str, frozenset[str]] = {
    "timesteps": _RL, "vec": _RL, "residual": _RL, "residual_scale": _RL, "config": _RL, "variant": _RL, "hp": _RL,
    "resume": _RL, "no_progress": _RL,
    "expert": _STUDENTS, "dataset": frozenset({"bc"}), "rounds": _STUDENTS, "steps_per_round": _STUDENTS,
    "beta_decay": frozenset({"dagger"}), "action_noise": _STUDENTS, "takeover": _STUDENTS, "fit_steps": _STUDENTS,
    "batch_size": _STUDENTS, "learning_rate": _STUDENTS, "huber": _STUDENTS, "final_learning_rate": _STUDENTS,
    "net_arch": _STUDENTS, "activation": _STUDENTS, "frame_stack": _STUDENTS, "command_history": _STUDENTS,
    "validation_size": _STUDENTS, "validation_suite": _STUDENTS, "adaptation_weight": _STUDENTS,
    "privileged_inputs": _STUDENTS,
}  # fmt: skip


def _family(algo: str) -> str:
    return "rl" if algo in ALGORITHMS else algo


def check_flags(algo: str, given: set[str], parser: argparse.ArgumentParser | None = None) -> None:
    """Refuse the first flag of ``given`` (argparse dests) that ``algo`` does not use (``FLAG_FAMILIES``).

    Raises:
        ValueError: Naming the flag, the algorithm and the algorithms that take it.
    """
    parser = parser or build_parser()
    options = {a.dest: a.option_strings[0] for a in parser._actions if a.option_strings}
    family = _family(algo)
    for dest in sorted(given, key=list(options).index):
        families = FLAG_FAMILIES.get(dest)
        if families is not None and family not in families:
            takers = [a for a in (*ALGORITHMS, *IMITATION_ALGORITHMS) if _family(a) in families]
            raise ValueError(f"{options[dest]}: not a setting of --algo {algo} (only of --algo {', '.join(takers)})")



def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of ``train.py`` and ``ur3-gym-train``."""
    p = ArgumentParser(prog="train.py", description="Train an SB3 agent on a ur3_gym tracking task.")
    p.add_argument("--algo", default="ppo", help=f"one of {list(ALGORITHMS + IMITATION_ALGORITHMS)} (default ppo; "
                   "bc and dagger: imitation students, see the imitation flags)")  # fmt: skip
    p.add_argument("--env", default="UR3LineTracking-v0", help=f"one of {list(ur3_gym.ENV_IDS)}")
    p.add_argument("--sim", choices=SIMS, default=None, help="backend (the same as --env-kwargs sim=NAME)")
    p.add_argument("--env-kwargs", action=ListAction, nargs="*", default=[], metavar="KEY=VALUE",
                   help="gym.make arguments, typed by the env signature (sim=kinematic, duration=2)")  # fmt: skip
    add_realism_argument(p)
    p.add_argument("--timesteps", type=positive_int, default=None,
                   help="steps to train (default: the config's budget; with --resume: what is left of the run's "
                   "budget, and N trains N more steps)")  # fmt: skip
    p.add_argument("--seed", type=int, default=DEFAULT_SEED,
                   help=f"seed (default {DEFAULT_SEED}); negative draws one and prints it")  # fmt: skip
    p.add_argument("--n-envs", type=positive_int, default=None, help="parallel environments (default: the config's)")
    p.add_argument("--vec", choices=VEC_KINDS, default=None,
                   help="how the environments are vectorised: native (ur3_gym.env.vector's batched env, the default "
                   "for the kinematic backend, with the config's large-batch 'native' settings), subproc (one process "
                   "each, the default for PyBullet) or dummy (one process)")  # fmt: skip
    p.add_argument("--residual", default=None, metavar="SPEC",
                   help="train a residual agent on this built-in controller (one of "
                   f"{', '.join(controller_spec_forms())}; arguments optional): the env receives "
                   "clip(base + scale * action, -1, 1); saved with the model")  # fmt: skip
    p.add_argument("--residual-scale", type=float, default=None, metavar="S",
                   help=f"factor of the agent's action in a residual agent (default {DEFAULT_RESIDUAL_SCALE})")
    p.add_argument("--config", default=str(DEFAULT_CONFIG), help="hyperparameter YAML keyed by env id")
    p.add_argument("--variant", default=None, metavar="NAME",
                   help="a named override set of the config entry (its 'variants', e.g. precision)")  # fmt: skip
    p.add_argument("--hp", action=ListAction, nargs="*", default=[], metavar="KEY=VALUE",
                   help="hyperparameters over the config's, values as YAML, dotted keys nest: "
                   "learning_rate=lin_6e-4 target_kl=0.05 policy_kwargs.log_std_init=-3 features=[heading,sincos] "
                   "log_std_max=[-2,-4]")  # fmt: skip
    p.add_argument("--out", default=None,
                   help="run folder, new or empty (default runs/ALGO_ENV_sSEED, or the --resume run)")  # fmt: skip
    p.add_argument("--resume", default=None, metavar="RUN_OR_CHECKPOINT",
                   help="continue the run in this folder (or from this checkpoint of it, its newest) as it was "
                   "configured: env, kwargs, seed, vectorisation, envs, hyperparameters and residual come from "
                   "the run; only --timesteps N (N more steps) may be added")  # fmt: skip
    p.add_argument("--overwrite", action="store_true", help="replace an earlier run in --out")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    add_imitation_arguments(p)
    return p


def add_imitation_arguments(parser) -> None:
    """The imitation flags of ``train.py`` (used with ``--algo bc`` or ``--algo dagger``)."""
    g = parser.add_argument_group("imitation (--algo bc, --algo dagger; ur3_gym.imitation.learners)")
    d = ImitationSettings()
    g.add_argument("--expert", default=None, metavar="SPEC",
                   help=f"the labeller: a built-in controller ({', '.join(controller_spec_forms())}; arguments "
                   "optional) or a privileged teacher (" + ", ".join(
                       f"{name}:" + ",".join(f"{k}={v:g}" for k, v in args.items())
                       for name, args in PRIVILEGED_TEACHERS.items()) + ": reads the env's truth)")  # fmt: skip
    g.add_argument("--dataset", default=None, metavar="ID", help="--algo bc: a Minari dataset of baselines/collect.py")
    g.add_argument("--rounds", type=int, default=d.rounds, help=f"collection and refit rounds (default {d.rounds})")
    g.add_argument("--steps-per-round", type=int, default=None, help="steps of every env a round (default: an episode)")
    g.add_argument("--beta-decay", type=float, default=d.beta_decay,
                   help=f"DAgger: the expert acts with probability beta_decay**i in round i (default {d.beta_decay})")
    g.add_argument("--action-noise", type=float, default=d.action_noise,
                   help="std of a noise on the expert's executed actions while collecting (DART), not on the labels "
                   f"(default {d.action_noise:g})")  # fmt: skip
    g.add_argument("--takeover", type=float, default=d.takeover, metavar="METRES",
                   help="while collecting, the expert drives every row whose error |e_p| + 0.1 theta exceeds this "
                   f"(default {d.takeover:g}; 0: never): the student's excursions stay where its labels teach it to "
                   "come back")  # fmt: skip
    g.add_argument("--fit-steps", type=int, default=d.fit_steps, help=f"gradient steps a round (default {d.fit_steps})")
    g.add_argument("--batch-size", type=int, default=d.batch_size, help=f"default {d.batch_size}")
    g.add_argument("--learning-rate", type=float, default=d.learning_rate, help=f"default {d.learning_rate:g}")
    g.add_argument("--huber", type=float, default=d.huber,
                   help=f"Huber threshold of the regression, action units (default {d.huber:g}; 0: squared error)")
    g.add_argument("--final-learning-rate", type=float, default=d.final_learning_rate,
                   help=f"the cosine decay's end, each round (default {d.final_learning_rate:g})")  # fmt: skip
    g.add_argument("--net-arch", type=int, action=ListAction, nargs="+", default=list(d.net_arch),
                   help="hidden widths (default 256 256)")
    g.add_argument("--activation", default=d.activation, choices=list(ACTIVATIONS), help=f"default {d.activation}")
    g.add_argument("--frame-stack", type=int, default=d.frame_stack, help="observations the student reads (default 1)")
    g.add_argument("--command-history", type=int, default=d.command_history, metavar="M",
                   help="the student's last M executed actions beside its observations: its memory of the commands "
                   "in flight (default 0)")  # fmt: skip
    g.add_argument("--adaptation-weight", type=float, default=d.adaptation_weight, metavar="W",
                   help="weight of the adaptation target: an extra head on the student's trunk fitted, beside the "
                   "action, to the episode's hidden parameters the privileged teacher reads (the calibration draw's "
                   "DH deviations, the delay); the action never reads it (default 0: off; needs memory and "
                   "--expert privileged-clik)")  # fmt: skip
    g.add_argument("--privileged-inputs", action="store_true",
                   help="give the student the episode's true hidden parameters as inputs: the upper bound of "
                   "adaptation, scored only where the env's truth is read (python:ur3_gym.imitation.adaptation:"
                   "informed_student:model=PATH); not an entry of the learner track")  # fmt: skip
    g.add_argument("--validation-size", type=int, default=d.validation_size,
                   help="validation references (default 100, or all of a smaller suite)")
    g.add_argument("--validation-suite", default=d.validation_suite, choices=list(VALIDATION_SUITES),
                   help="the held-out suite the best round is chosen on (default validation; near-singular-validation "
                        "for a student of the singularities)")  # fmt: skip


def evaluate_command(algo: str, env_id: str, env_kwargs: dict, model: pathlib.Path, run_dir: pathlib.Path) -> str:
    """The ``evaluate.py`` command that scores ``model`` on the task and backend it was trained on.

    It writes into ``RUN/evaluation``, a folder of its own, not the main job's ``results/evaluation``; a model
    trained on near-singular references is scored on the near-singular test suite.
    """
    kwargs = dict(env_kwargs)
    sim = kwargs.pop("sim", DEFAULT_BACKEND)
    argv = ["python", "baselines/evaluate.py", "--env", env_id, "--sim", sim, "--policy", f"{algo}:{model}"]
    if kwargs.pop("reference_distribution", "task") == "near-singular":  # trained there: scored there
        argv += ["--suite", "near-singular-test"]
    if kwargs:
        argv += ["--env-kwargs", *format_env_kwargs(kwargs)]
    return shlex.join([*argv, "--out", str(run_dir / "evaluation")])


def _given(argv: list[str] | None) -> set[str]:
    """The options that ``argv`` sets explicitly (``--seed 0`` included, though 0 is the default)."""
    parser = build_parser()
    for action in parser._actions:  # set_defaults(SUPPRESS) would not do: argparse types string defaults
        action.default = argparse.SUPPRESS
    return set(vars(parser.parse_args(argv)))


def _env_kwargs(args: argparse.Namespace, env_id: str) -> dict:
    """``--env-kwargs`` typed by ``env_id``'s signature, with ``--sim`` folded in as ``sim``."""
    env_kwargs = apply_realism(getattr(args, "realism", None), parse_env_kwargs(args.env_kwargs, env_id))
    sims = resolve_sim([args.sim] if args.sim else None, env_kwargs)
    return {"sim": sims[0], **env_kwargs} if sims else env_kwargs


def _resume_arguments(args: argparse.Namespace, given: set[str]) -> dict:
    """``TrainConfig`` fields of ``--resume``: the options given (checked there against the run), None for the rest."""
    if not pathlib.Path(args.resume).exists():
        raise ValueError(f"--resume {args.resume!r}: no such run folder or checkpoint")
    cfg = read_run_config(run_folder_for_resume(args.resume))
    if "env" in given:
        check_env_id(args.env)
    changes_env = given & {"sim", "env_kwargs", "realism"}
    kwargs = _env_kwargs(args, args.env if "env" in given else cfg["env_id"]) if changes_env else None
    if "seed" in given and args.seed < 0:
        raise ValueError(
            f"--seed {args.seed}: the run in {run_folder_for_resume(args.resume)} has its seed ({cfg['seed']}); "
            "--resume continues a run as it was configured, so leave --seed out"
        )
    # CLI option -> TrainConfig field; the ones not given stay None (the run's value).
    names = {"env": "env_id"}
    options = ("algo", "env", "seed", "n_envs", "vec", "config", "residual", "residual_scale", "out", "timesteps",
               "variant")  # fmt: skip
    out = {names.get(o, o): getattr(args, o) if o in given else None for o in options}
    overrides = parse_overrides(args.hp) if "hp" in given else None
    return {**out, "env_kwargs": kwargs, "overwrite": args.overwrite, "overrides": overrides}


def _run(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    command = shlex.join([sys.executable, *(sys.argv if argv is None else ["train.py", *argv])])
    given = _given(argv)
    if args.algo in (*ALGORITHMS, *IMITATION_ALGORITHMS):  # else check_algorithm below says what is expected
        check_flags(args.algo, given, parser)
    if args.resume:
        kwargs = _resume_arguments(args, given)
        out = run_folder_for_resume(args.resume)
    else:
        check_algorithm(args.algo, imitation=True)
        check_env_id(args.env)
        env_kwargs = _env_kwargs(args, args.env)
        if args.residual_scale is not None and not args.residual:
            raise ValueError("--residual-scale: only with --residual SPEC")
        seed = args.seed
        if seed < 0:
            seed = draw_seed()
            print(f"seed: drew {seed}", flush=True)
        out = pathlib.Path(args.out) if args.out else pathlib.Path("runs") / f"{args.algo}_{args.env}_s{seed}"
        kwargs = {"algo": args.algo, "env_id": args.env, "out": out, "timesteps": args.timesteps, "seed": seed,
                  "n_envs": args.n_envs, "env_kwargs": env_kwargs, "config": args.config, "vec": args.vec,
                  "residual": args.residual, "residual_scale": args.residual_scale,
                  "overwrite": args.overwrite, "variant": args.variant,
                  "overrides": parse_overrides(args.hp)}  # fmt: skip
    config = TrainConfig(**kwargs, resume=args.resume, progress_bar=not args.no_progress, command=command)
    try:
        if config.algo in IMITATION_ALGORITHMS:  # a student: ur3_gym.training.students's run
            final = run_imitation(args, config.env_kwargs, config.seed, out, command)
            print(f"saved {final}; evaluate with: "
                  f"{evaluate_command(args.algo, args.env, config.env_kwargs, final, out)}")  # fmt: skip
            return 0
        final = train(config)
    except KeyboardInterrupt:
        print(f"interrupted: saved {out / 'final_model.zip'}; continue with --resume {out}", file=sys.stderr)
        return 130
    cfg = RunFolder(out).config  # the run's own task and backend, whether new or resumed
    evaluate = evaluate_command(cfg["algo"], cfg["env_id"], cfg["env_kwargs"], final, out)
    print(f"saved {final}; evaluate with: {evaluate}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: one ``error: ...`` line and a non-zero status on failure.

    With ``argv`` None (the process's own command line: ``train.py``, ``ur3-gym-train``) SIGINT gets Python's
    default handler back first: a shell without job control starts a background command with SIGINT
    ignored, and Python keeps an inherited SIG_IGN, so Ctrl-C or ``kill -INT`` would not stop (and save)
    the run. Called with a list (a test, a notebook), the caller's handlers stay as they are.

    Args:
        argv: Arguments (default ``sys.argv[1:]``).

    Returns:
        The exit status: 0, 1 (a failure of the work), 2 (bad input) or 130 (Ctrl-C; the model is saved).
    """
    if argv is None and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
    return run_command(lambda: _run(argv))
