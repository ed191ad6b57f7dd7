"""Evaluate classical controllers and trained agents on the tracking tasks, with the same metrics.

``evaluate`` runs every (environment, backend, policy) combination for a number of seeded episodes and
writes, under the output folder:

* ``summary.json``: one record per combination (errors, compute time, manipulability, saturation, ...),
* ``episodes.csv``: the same metrics per episode,
* ``results.md``: a Markdown table (also printed),
* ``steps/*.csv``: the time series of each combination's first episode,
* ``plots/*.png``: joint angles, errors and reference-vs-achieved path of each first episode, like the
  report's figures, and one error comparison per task and backend.

Policy specs: a built-in name with optional arguments (``analytic-ik``, ``clik-pinv:gain=10``,
``clik-transpose:gain=1``, ``clik-dls:gain=10,damping=0.05``) or a trained SB3 model (``ppo:PATH.zip``,
``sac:PATH.zip``, ``td3:PATH.zip``).

Success (documented threshold): an episode succeeds when it reaches the end of the reference without a
termination and its position and orientation errors stay within the environment's
``success_position_threshold`` (5 mm) and ``success_orientation_threshold`` (5 deg) at every step.
"""

from __future__ import annotations

import argparse
import ast
import csv
import difflib
import json
import pathlib
import re
import sys
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

import ur3_gym
from ur3_gym import kinematics as kin
from ur3_gym.controllers import CLIK, AnalyticIK
from ur3_gym.observation import obs_slice

__all__ = [
    "BUILTIN_POLICIES",
    "DEFAULT_POLICIES",
    "SB3_ALGORITHMS",
    "PolicySpec",
    "parse_policy_spec",
    "make_policy",
    "run_episode",
    "episode_metrics",
    "evaluate",
    "main",
    "parse_env_kwargs",
    "check_env_id",
    "did_you_mean",
    "markdown_table",
]

# name -> (factory(robot, control_period, **args), allowed arguments with defaults)
BUILTIN_POLICIES = {
    "analytic-ik": (lambda robot, dt: AnalyticIK(robot, dt), {}),
    "clik-pinv": (lambda robot, dt, gain: CLIK("pinv", gain, robot=robot, control_period=dt), {"gain": 10.0}),
    "clik-transpose": (
        lambda robot, dt, gain: CLIK("transpose", gain, robot=robot, control_period=dt),
        {"gain": 10.0},
    ),
    "clik-dls": (
        lambda robot, dt, gain, damping: CLIK("dls", gain, damping, robot=robot, control_period=dt),
        {"gain": 10.0, "damping": 0.05},
    ),
}
SB3_ALGORITHMS = ("ppo", "sac", "td3")
DEFAULT_POLICIES = (
    "analytic-ik",
    "clik-pinv:gain=1",
    "clik-pinv:gain=10",
    "clik-transpose:gain=1",
    "clik-transpose:gain=10",
    "clik-dls:gain=1,damping=0.05",
    "clik-dls:gain=10,damping=0.05",
)
DEFAULT_SIMS = ("pybullet", "kinematic")


@dataclass(frozen=True)
class PolicySpec:
    """A parsed policy spec.

    Attributes:
        text: The spec as given.
        name: Built-in name or SB3 algorithm.
        args: Built-in arguments (empty for SB3).
        path: Model file for SB3 algorithms, else None.
    """

    text: str
    name: str
    args: dict
    path: pathlib.Path | None = None

    @property
    def slug(self) -> str:
        """A file-name-safe label."""
        label = f"{self.name}_{self.path.stem}" if self.path else self.text
        return re.sub(r"[^A-Za-z0-9._-]+", "_", label)


def did_you_mean(word: str, choices) -> str:
    """`` Did you mean A, B?`` for the choices closest to ``word``, or an empty string."""
    close = difflib.get_close_matches(word, list(choices), n=3, cutoff=0.4)
    return f" Did you mean {', '.join(close)}?" if close else ""


def check_env_id(env_id: str) -> None:
    """Raise ValueError, naming the closest registered ids, unless ``env_id`` is registered with Gymnasium."""
    if env_id not in gym.registry:
        raise ValueError(
            f"env {env_id!r}: not registered; expected one of {list(ur3_gym.ENV_IDS)}."
            + did_you_mean(env_id, ur3_gym.ENV_IDS)
        )


def parse_policy_spec(text: str) -> PolicySpec:
    """Parse ``name[:key=value,...]`` or ``algo:PATH.zip``.

    Args:
        text: The spec.

    Returns:
        The parsed spec.

    Raises:
        ValueError: Unknown name or argument, bad value, or missing model file.
    """
    name, _, rest = text.partition(":")
    if name in SB3_ALGORITHMS:
        if not rest:
            raise ValueError(f"policy {text!r}: expected {name}:PATH.zip, a model saved by train.py")
        path = pathlib.Path(rest)
        if not path.is_file() and path.with_suffix(".zip").is_file():
            path = path.with_suffix(".zip")
        if not path.is_file():
            raise ValueError(f"policy {text!r}: model file {str(path)!r} does not exist")
        return PolicySpec(text, name, {}, path)
    if name not in BUILTIN_POLICIES:
        valid = [*BUILTIN_POLICIES, *(f"{a}:PATH.zip" for a in SB3_ALGORITHMS)]
        raise ValueError(
            f"policy {text!r}: unknown policy {name!r}; expected one of {valid}.{did_you_mean(name, valid)}"
        )
    allowed = BUILTIN_POLICIES[name][1]
    args = dict(allowed)
    for item in filter(None, rest.split(",")):
        key, eq, value = item.partition("=")
        if not eq or key not in allowed:
            raise ValueError(
                f"policy {text!r}: expected arguments key=value with key in {sorted(allowed) or 'none'}, got {item!r}"
            )
        try:
            args[key] = float(value)
        except ValueError:
            raise ValueError(f"policy {text!r}: expected a number for {key}, got {value!r}") from None
    return PolicySpec(text, name, args)


def make_policy(spec: PolicySpec, env: gym.Env):
    """The policy object (with SB3's ``predict``) for a spec, configured for ``env``'s robot and period.

    Args:
        spec: Parsed spec.
        env: The environment the policy will act in.

    Returns:
        A built-in controller or a loaded SB3 model.
    """
    base = env.unwrapped
    if spec.path is None:
        factory = BUILTIN_POLICIES[spec.name][0]
        return factory(base.robot, base.dt, **spec.args)
    try:
        import stable_baselines3 as sb3
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError('evaluating trained models needs stable-baselines3: pip install "ur3-gym[train]"') from err
    algo = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[spec.name]
    model = algo.load(spec.path, device="cpu")
    if model.observation_space.shape != env.observation_space.shape:
        raise ValueError(
            f"policy {spec.text!r}: model observes shape {model.observation_space.shape}, "
            f"the environment gives {env.observation_space.shape}"
        )
    return model


def run_episode(env: gym.Env, policy, seed: int) -> dict[str, np.ndarray]:
    """Run one episode; return its time series.

    Args:
        env: Environment.
        policy: Object with SB3's ``predict``.
        seed: Reset seed.

    Returns:
        Arrays keyed by name: ``t``, ``q`` (n+1, 6), ``position_error``, ``orientation_error``, ``reward``,
        ``step_time`` (policy only, s), ``saturated`` (a joint at its speed limit), ``joint_limit``,
        ``desired_position``, ``position`` (n+1, 3), and ``terminated`` (bool).
    """
    obs, info = env.reset(seed=seed)
    q_slice = obs_slice("q")
    rows = {k: [] for k in ("t", "q", "position_error", "orientation_error", "desired_position", "position")}
    steps = {k: [] for k in ("reward", "step_time", "saturated", "joint_limit")}

    def record(obs, info):
        rows["t"].append(info["time"])
        rows["q"].append(obs[q_slice].astype(float))
        rows["position_error"].append(info["position_error"])
        rows["orientation_error"].append(info["orientation_error"])
        rows["desired_position"].append(info["desired_pose"][:3, 3])
        rows["position"].append(info["actual_pose"][:3, 3])

    record(obs, info)
    state, start, done, terminated = None, True, False, False
    while not done:
        tic = time.perf_counter()
        action, state = policy.predict(obs, state=state, episode_start=np.array([start]), deterministic=True)
        steps["step_time"].append(time.perf_counter() - tic)
        action = np.asarray(action, dtype=np.float32).reshape(6)
        steps["saturated"].append(bool(np.any(np.abs(action) >= 1.0 - 1e-6)))
        obs, reward, terminated, truncated, info = env.step(action)
        steps["reward"].append(reward)
        steps["joint_limit"].append(info["joint_limit_violation"])
        record(obs, info)
        start, done = False, terminated or truncated
    out = {k: np.asarray(v) for k, v in {**rows, **steps}.items()}
    out["terminated"] = np.asarray(terminated)
    return out


def episode_metrics(ep: dict, env: gym.Env) -> dict:
    """Errors, compute time, manipulability, saturation, return and success of one ``run_episode`` result."""
    base = env.unwrapped
    pe, oe = ep["position_error"][1:], ep["orientation_error"][1:]  # errors after each step
    return {
        "steps": len(pe),
        "rms_position_error_m": float(np.sqrt(np.mean(pe**2))),
        "max_position_error_m": float(pe.max()),
        "final_position_error_m": float(pe[-1]),
        "rms_orientation_error_rad": float(np.sqrt(np.mean(oe**2))),
        "max_orientation_error_rad": float(oe.max()),
        "final_orientation_error_rad": float(oe[-1]),
        "mean_step_time_s": float(ep["step_time"].mean()),
        "p95_step_time_s": float(np.percentile(ep["step_time"], 95)),
        "min_manipulability": float(kin.manipulability(ep["q"], base.robot.dh).min()),
        "saturation_steps": int(ep["saturated"].sum()),
        "joint_limit_hits": int(ep["joint_limit"].sum()),
        "terminated": bool(ep["terminated"]),
        "return": float(ep["reward"].sum()),
        "success": bool(
            not ep["terminated"]
            and pe.max() <= base.success_position_threshold
            and oe.max() <= base.success_orientation_threshold
        ),
    }


def _aggregate(episodes: list[dict], metrics: list[dict]) -> dict:
    pe = np.concatenate([ep["position_error"][1:] for ep in episodes])
    oe = np.concatenate([ep["orientation_error"][1:] for ep in episodes])
    st = np.concatenate([ep["step_time"] for ep in episodes])
    returns = np.array([m["return"] for m in metrics])
    rms_per_episode = np.array([m["rms_position_error_m"] for m in metrics])
    return {
        "episodes": len(episodes),
        "steps": int(sum(m["steps"] for m in metrics)),
        "rms_position_error_m": float(np.sqrt(np.mean(pe**2))),
        "rms_position_error_std_m": float(rms_per_episode.std()),
        "max_position_error_m": float(pe.max()),
        "final_position_error_m": float(np.mean([m["final_position_error_m"] for m in metrics])),
        "rms_orientation_error_rad": float(np.sqrt(np.mean(oe**2))),
        "max_orientation_error_rad": float(oe.max()),
        "final_orientation_error_rad": float(np.mean([m["final_orientation_error_rad"] for m in metrics])),
        "mean_step_time_s": float(st.mean()),
        "p95_step_time_s": float(np.percentile(st, 95)),
        "min_manipulability": float(min(m["min_manipulability"] for m in metrics)),
        "saturation_steps": int(sum(m["saturation_steps"] for m in metrics)),
        "joint_limit_hits": int(sum(m["joint_limit_hits"] for m in metrics)),
        "terminated_episodes": int(sum(m["terminated"] for m in metrics)),
        "mean_return": float(returns.mean()),
        "std_return": float(returns.std()),
        "success_rate": float(np.mean([m["success"] for m in metrics])),
    }


_TABLE_COLUMNS = (
    ("policy", "policy", "{}"),
    ("RMS pos [mm]", "rms_position_error_m", "mm"),
    ("max pos [mm]", "max_position_error_m", "mm"),
    ("final pos [mm]", "final_position_error_m", "mm"),
    ("RMS ori [deg]", "rms_orientation_error_rad", "deg"),
    ("max ori [deg]", "max_orientation_error_rad", "deg"),
    ("step mean [us]", "mean_step_time_s", "us"),
    ("step p95 [us]", "p95_step_time_s", "us"),
    ("min manip.", "min_manipulability", "{:.2e}"),
    ("saturated steps", "saturation_steps", "{}"),
    ("limit hits", "joint_limit_hits", "{}"),
    ("return", "mean_return", "{:.3f}"),
    ("success", "success_rate", "{:.0%}"),
)


def _cell(value, fmt: str) -> str:
    if fmt == "mm":
        return _number(value * 1e3)
    if fmt == "deg":
        return _number(np.degrees(value))
    if fmt == "us":
        return f"{value * 1e6:.0f}"
    return fmt.format(value)


def _number(x: float) -> str:
    # Fixed-point where readable, scientific for the tiny errors of exact trackers.
    return f"{x:.3f}" if x == 0 or abs(x) >= 1e-3 else f"{x:.1e}"


def markdown_table(records: list[dict]) -> str:
    """Markdown tables of evaluation records, one per (environment, backend).

    Args:
        records: Records as ``evaluate`` returns them.

    Returns:
        The Markdown text.
    """
    out = []
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        groups.setdefault((r["env_id"], r["sim"]), []).append(r)
    for (env_id, sim), rows in groups.items():
        out.append(f"### {env_id}, {sim} backend ({rows[0]['episodes']} episode(s) each)\n")
        out.append("| " + " | ".join(c[0] for c in _TABLE_COLUMNS) + " |")
        out.append("|" + "---|" * len(_TABLE_COLUMNS))
        for r in rows:
            out.append("| " + " | ".join(_cell(r[key], fmt) for _, key, fmt in _TABLE_COLUMNS) + " |")
        out.append("")
    return "\n".join(out)


def _write_steps_csv(path: pathlib.Path, ep: dict) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            ["t", *[f"q{i + 1}" for i in range(6)], "position_error_m", "orientation_error_rad"]
            + ["desired_x", "desired_y", "desired_z", "x", "y", "z"]
        )
        for i in range(len(ep["t"])):
            w.writerow(
                [f"{ep['t'][i]:.6g}", *(f"{v:.9g}" for v in ep["q"][i])]
                + [f"{ep['position_error'][i]:.9g}", f"{ep['orientation_error'][i]:.9g}"]
                + [f"{v:.9g}" for v in ep["desired_position"][i]]
                + [f"{v:.9g}" for v in ep["position"][i]]
            )


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:
        raise ImportError('plots need matplotlib: pip install "ur3-gym[plot]" (or pass --no-plots)') from err
    return plt


def _plot_episode(path: pathlib.Path, ep: dict, title: str) -> None:
    plt = _pyplot()
    fig = plt.figure(figsize=(15, 4.2))
    ax = fig.add_subplot(1, 3, 1)
    ax.plot(ep["t"], np.degrees(ep["q"]))
    ax.set(xlabel="t [s]", ylabel="joint angle [deg]", title="joint angles")
    ax.legend([f"q{i + 1}" for i in range(6)], fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(1, 3, 2)
    ax.plot(ep["t"][1:], ep["position_error"][1:] * 1e3, label="position [mm]")
    ax.set(xlabel="t [s]", ylabel="position error [mm]", title="tracking errors")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(ep["t"][1:], np.degrees(ep["orientation_error"][1:]), color="tab:orange", label="orientation [deg]")
    ax2.set_ylabel("orientation error [deg]", color="tab:orange")
    ax = fig.add_subplot(1, 3, 3, projection="3d")
    d, p = ep["desired_position"], ep["position"]
    ax.plot(d[:, 0], d[:, 1], d[:, 2], "k--", label="reference")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], "tab:blue", label="achieved")
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]", title="path (DH base frame)")
    ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_comparison(path: pathlib.Path, runs: list[tuple[str, dict]], title: str) -> None:
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for label, ep in runs:
        axes[0].semilogy(ep["t"][1:], np.maximum(ep["position_error"][1:] * 1e3, 1e-9), label=label)
        axes[1].semilogy(ep["t"][1:], np.maximum(np.degrees(ep["orientation_error"][1:]), 1e-9), label=label)
    axes[0].set(xlabel="t [s]", ylabel="position error [mm]")
    axes[1].set(xlabel="t [s]", ylabel="orientation error [deg]")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def evaluate(
    env_ids=None,
    policies=DEFAULT_POLICIES,
    episodes: int = 1,
    seed: int = 0,
    sims=DEFAULT_SIMS,
    env_kwargs: dict | None = None,
    out: str | pathlib.Path | None = "results/evaluation",
    plots: bool = True,
    progress: bool = True,
) -> list[dict]:
    """Evaluate policies on environments and backends; write the result files.

    Args:
        env_ids: Environment ids; default every id in ``ur3_gym.ENV_IDS``.
        policies: Policy specs (strings) or parsed ``PolicySpec``.
        episodes: Episodes per combination; episode i is reset with seed ``seed + i``.
        seed: Base seed.
        sims: Backends ("pybullet", "kinematic").
        env_kwargs: Extra ``gym.make`` keyword arguments (not ``sim``).
        out: Output folder, or None to write nothing.
        plots: Write PNG plots (needs matplotlib).
        progress: Print progress to stderr.

    Returns:
        One record per (environment, backend, policy).
    """
    env_ids = list(env_ids or ur3_gym.ENV_IDS)
    for env_id in env_ids:
        check_env_id(env_id)
    specs = [p if isinstance(p, PolicySpec) else parse_policy_spec(p) for p in policies]
    env_kwargs = dict(env_kwargs or {})
    if "sim" in env_kwargs:
        raise ValueError("env_kwargs: choose the backend with sims= (--sim), not env_kwargs['sim']")
    if episodes < 1:
        raise ValueError(f"episodes: expected at least 1, got {episodes}")
    out_dir = pathlib.Path(out) if out is not None else None
    if out_dir is not None:
        (out_dir / "steps").mkdir(parents=True, exist_ok=True)
        if plots:
            (out_dir / "plots").mkdir(parents=True, exist_ok=True)
            _pyplot()  # fail now, not after the runs, when matplotlib is missing
    records, episode_rows = [], []
    total = len(env_ids) * len(sims) * len(specs)
    done = 0
    started = time.perf_counter()
    for env_id in env_ids:
        for sim in sims:
            env = gym.make(env_id, sim=sim, **env_kwargs)
            first_episodes = []
            try:
                for spec in specs:
                    policy = make_policy(spec, env)
                    tic = time.perf_counter()
                    eps, metrics = [], []
                    for i in range(episodes):
                        ep = run_episode(env, policy, seed + i)
                        m = episode_metrics(ep, env)
                        eps.append(ep)
                        metrics.append(m)
                        episode_rows.append({"env_id": env_id, "sim": sim, "policy": spec.text, "episode": i,
                                             "seed": seed + i, **m})  # fmt: skip
                    record = {"env_id": env_id, "sim": sim, "policy": spec.text, **_aggregate(eps, metrics)}
                    records.append(record)
                    first_episodes.append((spec, eps[0]))
                    done += 1
                    if progress:
                        print(
                            f"[{done}/{total}] {env_id} sim={sim} {spec.text}: "
                            f"RMS position error {record['rms_position_error_m'] * 1e3:.4g} mm over {episodes} "
                            f"episode(s) ({time.perf_counter() - tic:.1f} s, {time.perf_counter() - started:.0f} s "
                            f"total)",
                            file=sys.stderr,
                            flush=True,
                        )
            finally:
                env.close()
            if out_dir is not None:
                stem = f"{env_id}_{sim}"
                for spec, ep in first_episodes:
                    _write_steps_csv(out_dir / "steps" / f"{stem}_{spec.slug}.csv", ep)
                    if plots:
                        _plot_episode(
                            out_dir / "plots" / f"{stem}_{spec.slug}.png", ep, f"{env_id}, {sim}: {spec.text}"
                        )
                if plots:
                    _plot_comparison(
                        out_dir / "plots" / f"{stem}_comparison.png",
                        [(s.text, ep) for s, ep in first_episodes],
                        f"{env_id}, {sim} backend: tracking errors",
                    )
    if out_dir is not None:
        (out_dir / "summary.json").write_text(json.dumps(records, indent=2))
        with (out_dir / "episodes.csv").open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(episode_rows[0]))
            writer.writeheader()
            writer.writerows(episode_rows)
        (out_dir / "results.md").write_text(markdown_table(records))
    return records


def parse_env_kwargs(items: list[str]) -> dict:
    """``["key=value", ...]`` -> kwargs; values are Python literals (``ast.literal_eval``) or bare strings."""
    kwargs = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key.isidentifier():
            raise ValueError(f"--env-kwargs: expected key=value, got {item!r}")
        try:
            kwargs[key] = ast.literal_eval(value)  # numbers, True/False/None, tuples; never code
        except (ValueError, SyntaxError):
            kwargs[key] = value  # a bare word is a string
    return kwargs


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of ``baselines/evaluate.py`` and ``ur3-gym-evaluate``."""
    p = argparse.ArgumentParser(
        prog="evaluate.py",
        description="Evaluate classical controllers and trained agents on the ur3_gym tracking tasks. "
        "With no arguments: every built-in controller on every registered task, both backends, fixed references.",
    )
    p.add_argument(
        "--env",
        action="append",
        dest="envs",
        metavar="ID",
        help=f"task id (repeatable); default all of {list(ur3_gym.ENV_IDS)}",
    )
    p.add_argument("--policy", action="append", dest="policies", metavar="SPEC",
                   help="analytic-ik, clik-pinv:gain=10, clik-transpose:gain=1, clik-dls:gain=10,damping=0.05, "
                   "ppo:PATH.zip, sac:PATH.zip, td3:PATH.zip (repeatable); default the built-ins")  # fmt: skip
    p.add_argument("--episodes", type=int, default=1, help="episodes per combination (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode (default 0)")
    p.add_argument(
        "--sim", action="append", dest="sims", choices=DEFAULT_SIMS, help="backend (repeatable); default both"
    )
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY=VALUE", help="extra gym.make arguments")
    p.add_argument("--out", default="results/evaluation", help="output folder (default results/evaluation)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    return p


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point.

    Args:
        argv: Arguments (default ``sys.argv[1:]``).

    Returns:
        The exit status.
    """
    args = build_parser().parse_args(argv)
    try:
        records = evaluate(
            env_ids=args.envs,
            policies=args.policies or DEFAULT_POLICIES,
            episodes=args.episodes,
            seed=args.seed,
            sims=tuple(args.sims or DEFAULT_SIMS),
            env_kwargs=parse_env_kwargs(args.env_kwargs),
            out=args.out,
            plots=not args.no_plots,
        )
    except (ValueError, ImportError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(markdown_table(records))
    print(f"wrote {args.out}/summary.json, episodes.csv, results.md, steps/, {'' if args.no_plots else 'plots/'}")
    return 0
