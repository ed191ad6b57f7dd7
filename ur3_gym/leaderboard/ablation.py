"""The ablation of the precision training settings: the leaderboard's large-batch PPO with each change added in turn.

Every run is the training's ``train()`` with a PPO config (the repository's ``baselines/leaderboard.yaml``: native
vector env, kinematic backend) plus the overrides of ``STEPS`` up to and including its step, so step i is step
i - 1 with one more change (``LADDERS``: that cumulative ladder, or the ``SINGLES``, each the baseline plus its
changes). ``REFERENCES``: ``"random"`` (the leaderboard's protocol: random references, model selection on the
validation suite, its median RMS position error on the curve) or ``"fixed"`` (the task's fixed reference, one
evaluation episode: a screen that learns ~40x faster, to see within a small budget whether a change helps or
breaks learning).

``run_ablation`` trains what an ``AblationConfig`` asks (a finished run of the same budget is kept, so running
again completes an ablation); ``write`` puts the results into a folder: ``<stem>.json`` (every run's curve:
timesteps, wall-clock seconds, median / mean RMS position error), ``<stem>.png`` (the error against steps and
against wall-clock, one row per task) and ``<stem>.md`` (the section of RESULTS.md, ``render``), ``stem``
being ``ablation_<reference>[_<name>]``. The repository's command line is ``baselines/ablation.py``.

The evaluation runs every ``eval_every`` steps in every run (a measurement, the same for all steps; the
leaderboard's own configs validate every 500 k, the precision variant every 100 k). Wall-clock includes the
evaluations and depends on the machine's load (recorded, ``load_average``): compare the steps axis across
machines, the wall-clock axis only within one ablation.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import platform
import time

from ur3_gym.records import RunFolder

TASKS = ("UR3LineTracking-v0", "UR3CircleTracking-v0")
REFERENCES = {"random": {"sim": "kinematic", "randomize": True}, "fixed": {"sim": "kinematic"}}
# Per-task action scales, measured by benchmarks/action_percentiles.py (the figures and their rule are in the
# comment at the end of ur3_gym/configs/hyperparams.yaml); the figure-eight needs the whole range (no scale).
ACTION_SCALE = {
    "UR3LineTracking-v0": [0.16, 0.083, 0.15, 0.055, 0.02, 0.076],
    "UR3CircleTracking-v0": [1.0, 1.0, 1.0, 1.0, 0.093, 0.51],
}

# (name, what it adds, overrides): each step adds its overrides to every earlier step's. The action-scale step
# takes its scale from ACTION_SCALE (per task). The order comes from a screen on the fixed line (300 k steps,
# seed 0, reference "fixed"): the changes that broke learning there (action scale, return normalisation) come
# last, so that they do not mask the others. The schedule comes before the smaller exploration: PPO's KL per
# update grows as 1 / std^2 at a fixed learning rate (Adam's step in the mean does not shrink with the std;
# measured with log_std_init -4 and lr 6e-4: approx_kl 0.1-0.9, clip fraction 0.5-0.8, no learning), so the
# std is annealed (a cap moving from -2 to -4 over the run) while the learning rate decays. target_kl 0.05 is a
# safeguard only: 0.02 stopped most updates after their first minibatch, and SB3 stops the value function's
# training with them. The action-rate weight is 0.01: at 1.0 the penalty on the sampled actions (mostly the
# exploration noise, 2 std^2 a joint) outweighed the tracking reward.
STEPS: tuple[tuple[str, str, dict], ...] = (
    ("baseline", "the leaderboard's PPO (log_std_init -2, constant lr 6e-4, linear reward)", {}),
    ("+ lr schedule", "lin_6e-4, target_kl 0.05, max_grad_norm 0.5",
     {"learning_rate": "lin_6e-4", "target_kl": 0.05, "max_grad_norm": 0.5}),
    ("+ precision reward", "0.1 x sum of 1 - tanh(e / sigma), sigma = 10, 1, 0.1 mm; action rate 0.01",
     {"training_reward": {"tanh_sigmas": [0.01, 0.001, 0.0001], "tanh_weight": 0.1, "action_rate": 0.01}}),
    ("+ annealed exploration", "log_std capped at -2 -> -4 over the run (std 0.135 -> 0.018)",
     {"log_std_max": [-2.0, -4.0]}),
    ("+ heading frame", "targets, errors, velocities turned by -q1", {"features": ["heading"]}),
    ("+ sin/cos", "sin q, cos q beside q", {"features": ["heading", "sincos"]}),
    ("+ error integral", "a leaky error integral (1 s), reset each episode",
     {"features": ["heading", "sincos", "error_integral"]}),
    ("+ preview", "preview_steps 3", {"preview_steps": 3}),
    ("+ action scale", "per-joint policy-output scale (1.25 x the adaptive DLS's largest action)",
     {"action_scale": "per task"}),
    ("+ return normalisation", "VecNormalize(norm_obs=False, norm_reward=True)", {"normalize_reward": True}),
)  # fmt: skip
# Single configurations (ladder "single"), each the baseline plus the changes named, not cumulative: which
# change of the ladder carries its gain, and what the precision variant (the leaderboard's config) gives.
_LR = {"learning_rate": "lin_6e-4", "target_kl": 0.05, "max_grad_norm": 0.5}
_REWARD = {"training_reward": {"tanh_sigmas": [0.01, 0.001, 0.0001], "tanh_weight": 0.1, "action_rate": 0.01}}
SINGLES: tuple[tuple[str, str, dict], ...] = (
    ("baseline", "the leaderboard's PPO", {}),
    ("baseline + heading frame", "the heading frame alone", {"features": ["heading"]}),
    ("lr schedule + precision reward + heading frame", "the ladder's steps 1, 2 and 4, no annealed exploration",
     {**_LR, **_REWARD, "features": ["heading"]}),
)  # fmt: skip
LADDERS = {"steps": (STEPS, True), "single": (SINGLES, False)}


def _merge(base: dict, override: dict) -> dict:
    out = dict(base)
    for key, value in override.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def step_overrides(index: int, env_id: str, eval_every: int, ladder: str = "steps") -> dict:
    """The overrides of step ``index`` on ``env_id``, with the ablation's measurement keys.

    In a cumulative ladder every step's up to ``index``, else the step's own.
    """
    rows, cumulative = LADDERS[ladder]
    out = {"eval_freq": int(eval_every), "checkpoint_freq": 10**9}  # one checkpoint a run is enough here
    for _, _, overrides in rows[: index + 1] if cumulative else rows[index : index + 1]:
        out = _merge(out, overrides)
    if out.get("action_scale") == "per task":
        out["action_scale"] = ACTION_SCALE.get(env_id)
    return out


def _slug(index: int, name: str) -> str:
    return f"{index}_" + "".join(c if c.isalnum() else "-" for c in name.strip("+ ")).strip("-")


def read_curve(run: pathlib.Path) -> list[dict]:
    """The validation curve of a run folder: timesteps, wall_s, median and mean RMS position error [m]."""
    rows = RunFolder(run).read_curve()
    return [{"timesteps": int(r["timesteps"]), "wall_s": float(r["wall_s"]),
             "median_rms_m": float(r["rms_position_error_m"]), "mean_rms_m": float(r["mean_rms_position_error_m"])}
            for r in rows]  # fmt: skip


def _finished(run: pathlib.Path, timesteps: int) -> bool:
    try:
        status = RunFolder(run).status
    except (OSError, ValueError):
        return False
    return status.get("state") == "finished" and status.get("timesteps", 0) >= timesteps


@dataclasses.dataclass(frozen=True)
class AblationConfig:
    """What an ablation trains: its hyperparameters, runs folder, tasks, seeds, budget and ladder.

    Attributes:
        hyperparams: The hyperparameter YAML whose PPO every run starts from (the repository's
            ``baselines/leaderboard.yaml``); the results name its file (``config``).
        runs: The folder of the run folders, ``<reference>[_<ladder>]/<task>_<step>_s<seed>`` in it.
        env_ids: The tasks.
        seeds: The seeds of each (task, step).
        timesteps: A run's training budget.
        eval_every: The evaluation's period [steps], the same in every run.
        steps: The indices of the ladder's steps to run (None: all).
        reference: A key of ``REFERENCES``.
        ladder: A key of ``LADDERS``: ``"steps"`` (``STEPS``, cumulative) or ``"single"`` (``SINGLES``).
        command: What each run's ``command.txt`` records before the ladder, step and name (a script, its path).
    """

    hyperparams: pathlib.Path
    runs: pathlib.Path
    env_ids: tuple[str, ...] = TASKS
    seeds: tuple[int, ...] = (0,)
    timesteps: int = 500_000
    eval_every: int = 50_000
    steps: tuple[int, ...] | None = None
    reference: str = "random"
    ladder: str = "steps"
    command: str = "ur3_gym.leaderboard.ablation"

    def __post_init__(self):
        for key, table in (("reference", REFERENCES), ("ladder", LADDERS)):
            if getattr(self, key) not in table:
                raise ValueError(f"{key}: {getattr(self, key)!r} is none of {sorted(table)}")
        rows = LADDERS[self.ladder][0]
        for index in self.steps or ():
            if not 0 <= index < len(rows):
                raise ValueError(f"steps: {index} is no step index (0..{len(rows) - 1})")


def run_ablation(config: AblationConfig) -> dict:
    """Train every (task, step, seed) of ``config`` not finished yet in its runs folder; the results.

    A run folder whose ``status.json`` says finished with at least the budget is kept and only read.

    Returns:
        The results as ``<stem>.json`` holds them (before ``write`` adds the summary): the settings, the machine,
        and per run its task, step, seed, folder (``run``, as ``config.runs`` gave it), overrides and curve.
    """
    timesteps, eval_every, seeds = config.timesteps, config.eval_every, config.seeds
    reference, ladder = config.reference, config.ladder
    env_kwargs = REFERENCES[reference]
    rows, cumulative = LADDERS[ladder]
    steps = range(len(rows)) if config.steps is None else sorted(set(config.steps))
    from ur3_gym.training import TrainConfig, train

    results = {"timesteps": timesteps, "eval_every": eval_every, "seeds": list(seeds),
               "config": pathlib.Path(config.hyperparams).name,
               "reference": reference, "ladder": ladder, "cumulative": cumulative, "env_kwargs": env_kwargs,
               "steps": [{"name": n, "adds": a} for n, a, _ in rows],
               "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                           "torch_threads": os.environ.get("UR3_GYM_TORCH_THREADS")}, "load_average": {},
               "runs": []}  # fmt: skip
    total = len(config.env_ids) * len(steps) * len(seeds)
    done = 0
    started = time.time()
    for env_id in config.env_ids:
        for index in steps:
            name = rows[index][0]
            for seed in seeds:
                done += 1
                folder = reference if ladder == "steps" else f"{reference}_{ladder}"
                run = pathlib.Path(config.runs) / folder / f"{env_id}_{_slug(index, name)}_s{seed}"
                overrides = step_overrides(index, env_id, eval_every, ladder)
                if _finished(run, timesteps):
                    print(f"[{done}/{total}] {env_id} {name} seed {seed}: finished earlier ({run})", flush=True)
                else:
                    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
                    print(f"[{done}/{total}] {env_id} {name} seed {seed}: training {timesteps:,} steps "
                          f"(load {load}) ...", flush=True)  # fmt: skip
                    tic = time.time()
                    train(TrainConfig("ppo", env_id, run, timesteps=timesteps, seed=seed, env_kwargs=env_kwargs,
                                      config=config.hyperparams, progress_bar=False, overwrite=True,
                                      overrides=overrides, command=f"{config.command} {ladder} {index} ({name})"))
                    results["load_average"][run.name] = [load, os.getloadavg()[0] if load is not None else None]
                    print(f"    {time.time() - tic:.0f} s ({time.time() - started:.0f} s total)", flush=True)
                curve = read_curve(run)
                best = min(curve, key=lambda r: r["median_rms_m"])
                print(f"    {'validation median' if reference == 'random' else 'fixed-reference RMS'} "
                      f"{curve[0]['median_rms_m'] * 1e3:.2f} mm at 0 -> "
                      f"{curve[-1]['median_rms_m'] * 1e3:.2f} mm at {curve[-1]['timesteps']:,} "
                      f"(best {best['median_rms_m'] * 1e3:.2f} mm at {best['timesteps']:,})", flush=True)  # fmt: skip
                results["runs"].append({"env_id": env_id, "step": index, "name": name, "seed": seed,
                                        "run": str(run), "overrides": overrides, "curve": curve})  # fmt: skip
    return results


def summary(results: dict) -> list[dict]:
    """Per (task, step), one figure per seed: the best and last validation median [mm], where the best was.

    Also the last mean, the run's wall-clock and the wall-clock to the first median <= 1 mm (None: never).
    """
    rows = []
    for env_id in dict.fromkeys(r["env_id"] for r in results["runs"]):
        for index, step in enumerate(results["steps"]):
            mine = [r for r in results["runs"] if r["env_id"] == env_id and r["step"] == index]
            if not mine:
                continue
            bests = [min(r["curve"], key=lambda c: c["median_rms_m"]) for r in mine]
            firsts = [next((c for c in r["curve"] if c["median_rms_m"] <= 1e-3), None) for r in mine]
            rows.append({
                "env_id": env_id, "step": index, "name": step["name"], "seeds": len(mine),
                "best_median_mm": [b["median_rms_m"] * 1e3 for b in bests],
                "best_at_steps": [b["timesteps"] for b in bests],
                "best_at_wall_s": [b["wall_s"] for b in bests],
                "last_median_mm": [r["curve"][-1]["median_rms_m"] * 1e3 for r in mine],
                "last_mean_mm": [r["curve"][-1]["mean_rms_m"] * 1e3 for r in mine],
                "wall_s": [r["curve"][-1]["wall_s"] for r in mine],
                "first_1mm_wall_s": [None if f is None else f["wall_s"] for f in firsts],
            })  # fmt: skip
    return rows


def _error_label(results: dict) -> str:
    random = results.get("reference", "random") == "random"
    return "validation median RMS [mm]" if random else "RMS, fixed reference [mm]"


def plot(results: dict, path: pathlib.Path) -> None:
    """The error against steps (left) and wall-clock (right), one row per task, one line per step and seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(r["env_id"] for r in results["runs"]))
    fig, axes = plt.subplots(len(tasks), 2, figsize=(11, 3.8 * len(tasks)), squeeze=False)
    colours = plt.get_cmap("tab10").colors
    markers = "o^sv<>Dph*"
    for row, env_id in zip(axes, tasks, strict=True):
        for r in (r for r in results["runs"] if r["env_id"] == env_id):
            style = {"color": colours[r["step"] % 10], "marker": markers[r["step"] % 10], "markersize": 3,
                     "linestyle": ("-", "--", ":")[r["seed"] % 3]}  # fmt: skip
            label = r["name"] if r["seed"] == results["seeds"][0] else None
            median = [c["median_rms_m"] * 1e3 for c in r["curve"]]
            row[0].plot([c["timesteps"] for c in r["curve"]], median, label=label, **style)
            row[1].plot([c["wall_s"] for c in r["curve"]], median, **style)
        for ax, xlabel in zip(row, ("training steps", "wall-clock [s]"), strict=True):
            ax.axhline(1.0, color="grey", linewidth=0.8, linestyle="-.")  # the goal: 1 mm
            ax.set(xlabel=xlabel, ylabel=_error_label(results), yscale="log", title=env_id)
            ax.grid(True, alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=5, fontsize=8, bbox_to_anchor=(0.5, -0.01 * len(tasks)))
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _cells(values, fmt="{:.2f}") -> str:
    return " / ".join("-" if v is None else fmt.format(v) for v in values)


def render(results: dict) -> list[str]:
    """The Markdown section of RESULTS.md: the steps, one table per task, the figure."""
    seeds = results["seeds"]
    reference = results.get("reference", "random")
    stem = results.get("stem", f"ablation_{reference}")
    cumulative = results.get("cumulative", True)
    ladder = results.get("ladder", "steps")
    what = ("random references, the validation suite's median RMS" if reference == "random"
            else "the task's fixed reference, the RMS of one evaluation episode")  # fmt: skip
    error = "validation median" if reference == "random" else "RMS"
    title = "one at a time" if cumulative else "single configurations"
    how = "Each step adds one change to the one above." if cumulative else "Each row is the baseline plus its changes."
    envs = " ".join(dict.fromkeys(r["env_id"] for r in results["runs"]))
    out = [
        f"## Ablation ({reference} references): the precision training settings, {title}\n",
        f"`python baselines/ablation.py --reference {reference} --ladder {ladder} --timesteps {results['timesteps']} "
        f"--eval-every {results['eval_every']} --seeds {' '.join(map(str, seeds))} --env {envs}`: the "
        f"leaderboard's large-batch PPO (`baselines/leaderboard.yaml`, native vector env), {what}, "
        f"{results['timesteps']:,} steps a run, {len(seeds)} seed(s), evaluated every {results['eval_every']:,} "
        f"steps. {how} Figures per seed (a / b / c); wall-clock on this machine under its load at the time "
        "(2 cores shared with other jobs, one torch thread), evaluations included.\n",
        "| step | adds |", "|---|---|",
        *[f"| {s['name']} | {s['adds']} |" for s in results["steps"]], "",
    ]  # fmt: skip
    rows = summary(results)
    for env_id in dict.fromkeys(r["env_id"] for r in rows):
        out += [f"### {env_id}\n",
                f"| step | best {error} [mm] | at steps | last {error} [mm] | last mean [mm] | run wall [s] "
                f"| wall to {error} <= 1 mm [s] |", "|---|---|---|---|---|---|---|"]  # fmt: skip
        for r in (r for r in rows if r["env_id"] == env_id):
            out.append(f"| {r['name']} | {_cells(r['best_median_mm'])} | {_cells(r['best_at_steps'], '{:,}')} "
                       f"| {_cells(r['last_median_mm'])} | {_cells(r['last_mean_mm'])} "
                       f"| {_cells(r['wall_s'], '{:.0f}')} | {_cells(r['first_1mm_wall_s'], '{:.0f}')} |")  # fmt: skip
        out.append("")
    out.append(f"![ablation](results/ablation/{stem}.png)\n")
    return out


def write(results: dict, out: pathlib.Path) -> None:
    """``<stem>.json``, ``.png`` and ``.md`` into ``out`` (``stem``: ``ablation_<reference>[_<name>]``)."""
    out.mkdir(parents=True, exist_ok=True)
    results = {**results, "summary": summary(results)}
    stem = results.get("stem", f"ablation_{results.get('reference', 'random')}")
    (out / f"{stem}.json").write_text(json.dumps(results, indent=2) + "\n")
    plot(results, out / f"{stem}.png")
    (out / f"{stem}.md").write_text("\n".join(render(results)) + "\n")
    print(f"wrote {out / stem}.json, .png, .md", flush=True)

