"""Training sweeps on Ray Tune: the grid algo x task x backend x residual x seed, each trial one run folder.

Locally by default; on a Ray cluster when ``RAY_ADDRESS`` is set. See ``ur3_gym.training.sweep`` and ``--help``.
Replaces ``baselines/train_learned.sh``: the budgets of ``baselines/RESULTS.md`` are

    python baselines/sweep.py --algo ppo --env UR3LineTracking-v0 UR3CircleTracking-v0 UR3FigureEightTracking-v0 \
        --sim kinematic --residual none clik-dls:gain=10,damping=0.05 --seeds 0 1 2 --env-kwargs randomize=true
"""

from __future__ import annotations

import sys

import ur3_gym
from ur3_gym.cliutil import SIMS, ArgumentParser, ListAction, parse_env_kwargs, positive_int, run_command
from ur3_gym.policies.algorithms import ALGORITHMS


def build_parser() -> ArgumentParser:
    """The command-line interface of ``baselines/sweep.py``."""
    description = ("Train a grid of ur3_gym agents as Ray Tune trials (one run folder each; finished runs are "
                   "skipped). Local by default, a Ray cluster with RAY_ADDRESS.")  # fmt: skip
    p = ArgumentParser(prog="sweep.py", description=description)
    p.add_argument("--algo", action=ListAction, nargs="+", default=["ppo"], choices=ALGORITHMS,
                   help="algorithms (default ppo)")
    p.add_argument("--env", action=ListAction, nargs="+", default=list(ur3_gym.ENV_IDS), dest="envs", metavar="ID",
                   help="env ids (default every task)")  # fmt: skip
    p.add_argument("--sim", action=ListAction, nargs="+", default=["kinematic"], choices=SIMS,
                   help="backends (default kinematic)")
    p.add_argument("--residual", action=ListAction, nargs="+", default=["none"], metavar="SPEC",
                   help="'none' (pure agents) and/or base controller specs of residual agents")  # fmt: skip
    p.add_argument("--residual-scale", type=float, default=0.1, help="residual agents' action factor (default 0.1)")
    p.add_argument("--seeds", action=ListAction, nargs="+", type=int, default=[0, 1, 2], help="seeds (default 0 1 2)")
    p.add_argument("--timesteps", type=positive_int, default=None, help="budget per run (default: the config's)")
    p.add_argument("--config", default=None, help="hyperparameter YAML (default ur3_gym/configs/hyperparams.yaml)")
    p.add_argument("--variant", default=None, metavar="NAME",
                   help="a named override set of the config's entries for every trial (e.g. precision)")  # fmt: skip
    p.add_argument("--env-kwargs", action=ListAction, nargs="*", default=[], metavar="KEY=VALUE",
                   help="gym.make arguments of every run (randomize=true)")  # fmt: skip
    p.add_argument("--out", default="runs/sweep", help="sweep folder (default runs/sweep)")
    p.add_argument("--cpus-per-trial", type=float, default=1.0, help="cores per trial (default 1)")
    p.add_argument("--num-cpus", type=positive_int, default=None, help="cores of the local Ray (default all)")
    p.add_argument("--dry-run", action="store_true", help="list the trials and exit")
    return p


def _run(argv: list[str] | None) -> int:
    from ur3_gym.training.sweep import SweepGrid, grid, sweep

    args = build_parser().parse_args(argv)
    env_kwargs = parse_env_kwargs(args.env_kwargs, args.envs)
    axes = SweepGrid(args.algo, args.envs, args.sim, args.residual, args.seeds, args.timesteps, args.config,
                     env_kwargs, args.residual_scale, args.variant)  # fmt: skip
    trials = grid(axes, args.out)
    if args.dry_run:
        print("\n".join(t.out for t in trials))
        return 0
    summaries = sweep(trials, args.out, args.cpus_per_trial, args.num_cpus)
    for s in summaries:
        best = s["best_selection_rms_position_error_m"]
        print(f"{s['state']:9s} {s['name']}  best selection RMS {best * 1e3:.3f} mm" if best is not None else s["name"])
    print(f"wrote {args.out}/sweep.json")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point: one ``error: ...`` line and a non-zero status on failure (2 bad input, 1 failed work)."""
    return run_command(lambda: _run(argv))


if __name__ == "__main__":
    sys.exit(main())
