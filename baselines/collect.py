r"""Write a Minari dataset of a policy's episodes on a tracking task (``ur3_gym.imitation.datasets``), locally.

Usage::

    python baselines/collect.py --env UR3CircleTracking-v0 --policy analytic-ik --suite test --sim kinematic \\
        --out ur3/circle-analytic-ik-test-v0
    python baselines/collect.py --env UR3LineTracking-v0 --policy privileged-clik --episodes 50 \\
        --env-kwargs sim=kinematic randomize=true --realism typical --out ur3/line-teacher-typical-v0

``--policy`` takes every policy spec of ``evaluate.py`` (built-in controllers, ``ppo|sac|td3|bc|dagger:PATH.zip``)
and the privileged teacher ``privileged-clik[:horizon=H,...]`` (``ur3_gym.imitation.teachers``: it reads the env's
truth; its dataset's observations are still the env's own). ``--suite validation|test`` gives one episode per held-out
reference (``--suite-size K``: the first K), ``--episodes N`` N episodes of the env's own references (random ones
with ``--env-kwargs randomize=true``); episode i is reset with seed ``--seed + i``. The dataset goes to
``MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``) as ``--out``, Minari's dataset id
(``[namespace/]name-vN``); ``minari.load_dataset(ID)`` reads it. Nothing is uploaded.
"""

from __future__ import annotations

import sys

import ur3_gym
from ur3_gym import suites
from ur3_gym.cliutil import (
    ArgumentParser,
    ListAction,
    add_realism_argument,
    apply_realism,
    check_env_id,
    parse_env_kwargs,
    positive_int,
    resolve_sim,
    run_command,
)
from ur3_gym.threads import set_torch_threads


def build_parser() -> ArgumentParser:
    """The command line of ``baselines/collect.py``."""
    p = ArgumentParser(prog="collect.py", description=__doc__.splitlines()[0])
    p.add_argument("--env", required=True, help=f"task id, one of {list(ur3_gym.ENV_IDS)}")
    p.add_argument("--policy", required=True, metavar="SPEC",
                   help="a policy spec of evaluate.py (analytic-ik, clik-adaptive-dls:gain=10, ppo:PATH.zip, "
                   "bc:PATH.zip, ...) or privileged-clik[:horizon=H] (reads the env's truth)")  # fmt: skip
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--suite", choices=list(suites.SUITE_SIZES), help="one episode per held-out reference")
    which.add_argument("--episodes", type=positive_int, help="episodes of the env's own references")
    p.add_argument("--suite-size", type=positive_int, default=None, metavar="K", help="the first K suite references")
    p.add_argument("--sim", choices=ur3_gym.sim.SIMS, default=None, help="backend (as --env-kwargs sim=)")
    p.add_argument("--env-kwargs", action=ListAction, nargs="*", default=[], metavar="KEY=VALUE",
                   help="gym.make arguments")
    add_realism_argument(p)
    p.add_argument("--seed", type=int, default=0, help="reset seed of the first episode (default 0)")
    p.add_argument("--out", required=True, metavar="DATASET_ID", help="Minari dataset id, e.g. ur3/circle-ik-v0")
    return p


def _policy_factory(spec: str):
    """``env -> policy`` for a spec: the privileged teacher, or evaluate.py's policies."""
    from ur3_gym.imitation.teachers import PRIVILEGED_TEACHERS, ExpertPolicy, check_expert_spec, make_expert

    if spec.partition(":")[0] in PRIVILEGED_TEACHERS:
        check_expert_spec(spec)  # fails now, before any episode
        return lambda env: ExpertPolicy(make_expert(spec, env), env)
    from ur3_gym.policies.specs import make_policy, parse_policy_spec

    parsed = parse_policy_spec(spec)  # fails now, before any episode
    return lambda env: make_policy(parsed, env)


def _run(argv) -> int:
    args = build_parser().parse_args(argv)
    check_env_id(args.env)
    env_kwargs = apply_realism(args.realism, parse_env_kwargs(args.env_kwargs, args.env))
    sims = resolve_sim([args.sim] if args.sim else None, env_kwargs)
    if sims:
        env_kwargs = {**env_kwargs, "sim": sims[0]}
    factory = _policy_factory(args.policy)
    set_torch_threads()
    from ur3_gym.imitation.datasets import DatasetEpisodes, collect_dataset

    def progress(i, n):
        print(f"\r[{i}/{n}] episodes", end="" if i < n else "\n", file=sys.stderr, flush=True)

    episodes = DatasetEpisodes(args.suite, args.suite_size, args.episodes, args.seed)
    dataset = collect_dataset(args.env, factory, args.out, policy_spec=args.policy, episodes=episodes,
                              env_kwargs=env_kwargs, progress=progress)  # fmt: skip
    print(f"wrote dataset {args.out}: {dataset.total_episodes} episodes, {dataset.total_steps} steps "
          f"(minari.load_dataset({args.out!r}))")  # fmt: skip
    return 0


def main(argv=None) -> int:
    """Entry point: one ``error: ...`` line and a non-zero status on failure."""
    return run_command(lambda: _run(argv))


if __name__ == "__main__":
    sys.exit(main())
