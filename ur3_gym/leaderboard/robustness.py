"""The robustness study: how the classical controllers degrade under each imperfection of a real arm.

Every controller of the leaderboard, the delay-compensated CLIK and the realistic track's MPC (with and without
its Kalman filter) on the test suite of each task (kinematic backend, one batch of the native vector env per
condition and env options): each term of the ``"typical"`` preset of :mod:`ur3_gym.realism` alone at 0, 0.5, 1
and 2 times its typical value, and the whole preset. The realism draws are seeded (env i of a condition with
``SEED + i``), so every controller meets the same calibration errors, noise and jitter. The controllers know the
nominal model only; the delay-compensated CLIK is told the typical delay (``action_delay + action_delay_jitter /
2``, a figure of the system) in every condition, never the true one, and the MPC likewise the typical delay and
speed-loop lag (its defaults). Each controller's env carries the options it declares
(``controllers.required_env_options``: the MPC's preview of its horizon); the others ignore the previewed
entries, and the preview changes no episode.

``run`` scores the study (``merge`` adds controllers to a stored one); ``write`` puts its files in a folder:
``robustness.json`` (per reference RMS position errors, and the median with its 95 % bootstrap interval per
controller and condition), ``robustness.csv`` and ``robustness_<task>.png`` (median RMS error against the
magnitude, a panel per term, a line per controller), and its section (``render``) into a Markdown file.
The repository's command line is ``baselines/robustness.py``.
"""

from __future__ import annotations

import csv
import json
import pathlib
import time

import numpy as np

import ur3_gym
from ur3_gym import controllers, suites
from ur3_gym.evaluation.batched import make_batch_env, run_batch
from ur3_gym.evaluation.stats import bootstrap_ci
from ur3_gym.policies.rollout import episode_metrics
from ur3_gym.realism import PRESETS

TYPICAL = PRESETS["typical"]
# Each term of the typical preset that the kinematic backend models, as it scales with a magnitude.
TERMS = (
    "dh_error_std",
    "action_delay",
    "action_delay_jitter",
    "velocity_time_constant",
    "joint_noise_std",
    "encoder_resolution",
    "pose_sensor_noise",
)
MAGNITUDES = (0.0, 0.5, 1.0, 2.0)
TYPICAL_DELAY = TYPICAL.action_delay + 0.5 * TYPICAL.action_delay_jitter
CONTROLLERS = (
    "analytic-ik",
    "clik-pinv:gain=10",
    "clik-transpose:gain=10",
    "clik-dls:gain=10,damping=0.05",
    "clik-adaptive-dls:gain=10,damping=0.05,eps=0.05",
    f"clik-delay-compensated:gain=10,damping=0.05,eps=0.05,delay={TYPICAL_DELAY:g}",
    # The leaderboard's realistic-track MPC: its defaults are the typical delay and lag, as the CLIK's above.
    "mpc",
    "mpc:estimator=kalman",
)
SEED = 7_000_000  # env i of every condition is seeded SEED + i: the same draws for every controller
SHORT = {
    "analytic-ik": "analytic IK",
    "clik-pinv": "pinv",
    "clik-transpose": "transpose",
    "clik-dls": "DLS",
    "clik-adaptive-dls": "adaptive DLS",
    "clik-delay-compensated": "delay-comp. CLIK",
    "mpc": "MPC",
    "mpc:estimator=kalman": "MPC + Kalman",
}


def scaled(term: str, magnitude: float) -> dict:
    """The realism fields of ``term`` at ``magnitude`` times its typical value."""
    value = getattr(TYPICAL, term)
    if isinstance(value, tuple):
        return {term: tuple(magnitude * v for v in value)}
    return {term: magnitude * value}


def conditions() -> list[tuple[str, float, dict | str]]:
    """(term, magnitude, realism) of every condition: the ideal arm, each term at each magnitude, the preset."""
    out = [("ideal", 0.0, "ideal")]
    for term in TERMS:
        out += [(term, m, scaled(term, m)) for m in MAGNITUDES if m > 0]
    out.append(("typical", 1.0, "typical"))
    return out


def label(spec: str) -> str:
    """A short name of a controller spec for tables and legends (the whole spec's, else its name's)."""
    return SHORT.get(spec, SHORT.get(spec.partition(":")[0], spec))


def _median(x, axis=-1):
    return np.median(x, axis=axis)


def _option_groups(specs) -> list[tuple[dict, list[str]]]:
    """The specs grouped by the env options they declare (``controllers.required_env_options``), in order."""
    groups: list[tuple[dict, list[str]]] = []
    for spec in specs:
        options = controllers.required_env_options(spec)
        group = next((g for g in groups if g[0] == options), None)
        if group is None:
            groups.append((options, [spec]))
        else:
            group[1].append(spec)
    return groups


def run(env_ids, size: int, todo=None, specs=CONTROLLERS) -> dict:
    """Score every controller of ``specs`` in every condition of ``todo`` (default all); JSON-ready results.

    The controllers that declare the same env options (none, or the MPC's preview) share one batch env per
    condition; the rows come in the order of the conditions, then of ``specs``.

    Args:
        env_ids: The tasks, each on its test suite.
        size: References a task (a prefix of the suite).
        todo: The conditions, as ``conditions`` gives them (default all of them).
        specs: The controller specs.

    Returns:
        The study as ``robustness.json`` holds it: its settings, and per task a row per condition and controller.
    """
    results = {"suite": "test", "size": size, "controllers": list(specs), "seed": SEED,
               "typical": TYPICAL.as_dict(), "magnitudes": list(MAGNITUDES), "envs": {},
               "versions": {"ur3_gym": ur3_gym.__version__}}
    todo = conditions() if todo is None else todo
    groups = _option_groups(specs)
    for env_id in env_ids:
        suite = suites.suite(env_id, "test", size)
        rows = []
        start = time.perf_counter()
        for n, (term, magnitude, realism) in enumerate(todo):
            scored = {}
            for options, members in groups:
                venv = make_batch_env(env_id, size, {"realism": realism, **options})
                try:
                    for spec in members:
                        policy = controllers.make(spec, venv)
                        episodes = run_batch(venv, policy, suite.poses, SEED)
                        scored[spec] = [episode_metrics(ep, venv) for ep in episodes]
                finally:
                    venv.close()
            for spec in specs:
                metrics = scored[spec]
                rms = np.array([m["rms_position_error_m"] for m in metrics])
                rows.append({
                    "term": term, "magnitude": magnitude, "controller": spec,
                    "median_rms_mm": float(np.median(rms) * 1e3),
                    "median_rms_ci_mm": [v * 1e3 for v in bootstrap_ci(rms, _median)],
                    "success_rate": float(np.mean([m["success"] for m in metrics])),
                    "rms_mm": (rms * 1e3).tolist(),
                })  # fmt: skip
            print(f"{env_id}: {n + 1}/{len(todo)} conditions ({term} x{magnitude:g}), "
                  f"{time.perf_counter() - start:.0f} s", flush=True)
        results["envs"][env_id] = rows
    return results


def merge(stored: dict, new: dict) -> dict:
    """``stored`` with the controllers of ``new`` (a ``run`` of the same size and seed) added or replaced.

    The controllers keep ``CONTROLLERS``' order (any other after them); each task's rows come in the order of
    the conditions, then of the controllers, as a whole ``run`` writes them. A task that ``new`` leaves out keeps
    its rows (its cells of the new controllers stay empty until a run for it is merged too): the tasks can be
    added by runs of their own, one after the other or side by side.

    Args:
        stored: A study, as ``run`` returned it or ``robustness.json`` holds it.
        new: The study of the controllers to add.

    Returns:
        The merged study (``stored`` is left as it was).

    Raises:
        ValueError: ``new`` is of another size, seed or suite: its rows would not compare.
    """
    for key in ("size", "seed", "suite"):
        if new[key] != stored[key]:
            raise ValueError(f"{key} {new[key]} against the stored study's {stored[key]}: the rows would not compare")
    specs = list(dict.fromkeys([*stored["controllers"], *new["controllers"]]))
    specs.sort(key=lambda s: CONTROLLERS.index(s) if s in CONTROLLERS else len(CONTROLLERS))
    order = {(term, magnitude): i for i, (term, magnitude, _) in enumerate(conditions())}
    envs = dict(stored["envs"])
    for env_id, rows in new["envs"].items():
        kept = [r for r in stored["envs"].get(env_id, []) if r["controller"] not in new["controllers"]]
        envs[env_id] = sorted([*kept, *rows], key=lambda r: (order.get((r["term"], r["magnitude"]), len(order)),
                                                             specs.index(r["controller"])))  # fmt: skip
    return {**stored, "controllers": specs, "envs": envs,
            "versions": {**stored.get("versions", {}), **new["versions"]}}  # fmt: skip


def _row(rows, term, magnitude, spec):
    for r in rows:
        if r["term"] == term and r["magnitude"] == magnitude and r["controller"] == spec:
            return r
    return None


def _cell(r) -> str:
    if r is None:
        return "-"
    lo, hi = r["median_rms_ci_mm"]
    return f"{r['median_rms_mm']:.3g} [{lo:.3g}, {hi:.3g}]"


def render(data: dict) -> list[str]:
    """The markdown sections of RESULTS.md: per task, median RMS [mm] per controller at 1x each term."""
    specs = data["controllers"]
    out = [
        "## Robustness: the classical controllers under a real arm's imperfections\n",
        f"`python baselines/robustness.py`: test suite ({data['size']} references a task), kinematic backend, each "
        "term of the `\"typical\"` realism preset alone at its typical value (1x; the JSON and the plots also hold "
        "0.5x and 2x), and the whole preset. Median RMS position error [mm] with 95 % bootstrap intervals; the "
        "realism draws are the same for every controller. The delay-compensated CLIK is told the typical delay "
        f"({TYPICAL_DELAY * 1e3:g} ms), never the true one; the MPC (`mpc`, and `mpc:estimator=kalman` with its "
        f"Kalman filter) likewise the typical delay and speed-loop lag ({TYPICAL.velocity_time_constant * 1e3:g} ms, "
        "its defaults), and reads the env's preview of its horizon.\n",
    ]
    for env_id, rows in data["envs"].items():
        lines = [f"### {env_id}\n", "| condition | " + " | ".join(label(s) for s in specs) + " |",
                 "|---|" + "---|" * len(specs)]
        for term, magnitude in [("ideal", 0.0), *[(t, 1.0) for t in TERMS], ("typical", 1.0)]:
            name = "ideal arm" if term == "ideal" else ("whole `typical` preset" if term == "typical" else f"`{term}`")
            lines.append(f"| {name} | " + " | ".join(_cell(_row(rows, term, magnitude, s)) for s in specs) + " |")
        out += ["\n".join(lines), ""]
        scored = [s for s in specs if _row(rows, "typical", 1.0, s) is not None]  # a study being added to
        best = min(scored, key=lambda s: _row(rows, "typical", 1.0, s)["median_rms_mm"])
        out.append(f"Under the whole preset the best is {label(best)} "
                   f"({_row(rows, 'typical', 1.0, best)['median_rms_mm']:.3g} mm median). "
                   f"![robustness](results/robustness/robustness_{env_id}.png)\n")
    return out


def write_csv(data: dict, path: pathlib.Path) -> None:
    """Write the study ``data`` as a CSV file at ``path``: one row per task, condition and controller."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["env_id", "term", "magnitude", "controller", "median_rms_mm", "ci_low_mm", "ci_high_mm",
                    "success_rate"])
        for env_id, rows in data["envs"].items():
            for r in rows:
                w.writerow([env_id, r["term"], r["magnitude"], r["controller"], f"{r['median_rms_mm']:.6g}",
                            f"{r['median_rms_ci_mm'][0]:.6g}", f"{r['median_rms_ci_mm'][1]:.6g}",
                            f"{r['success_rate']:.3f}"])


def plot(data: dict, out: pathlib.Path) -> list[pathlib.Path]:
    """Draw a PNG per task into the folder ``out``: median RMS error against each term's magnitude.

    A panel per term, a line per controller; a controller missing from a condition (a study being added to) is
    drawn through the conditions it has.

    Returns:
        The paths of the PNG files, ``robustness_<task>.png``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for env_id, rows in data["envs"].items():
        fig, axes = plt.subplots(2, 4, figsize=(15, 7), sharey=True)
        for ax, term in zip(axes.flat, TERMS, strict=False):
            for spec in data["controllers"]:
                points = [(m, _row(rows, "ideal", 0.0, spec) if m == 0 else _row(rows, term, m, spec))
                          for m in data["magnitudes"]]
                points = [(m, r["median_rms_mm"]) for m, r in points if r is not None]  # a partial study
                # The MPCs dashed, apart from the CLIK family at a glance; hollow squares around small diamonds,
                # since with and without the filter they often coincide.
                style = {"marker": "o"}
                if spec.startswith("mpc"):
                    kalman = "estimator=kalman" in spec
                    style = {"linestyle": ":" if kalman else "--", "marker": "D" if kalman else "s",
                             "markersize": 4 if kalman else 9, "fillstyle": "full" if kalman else "none"}  # fmt: skip
                ax.plot(*zip(*points, strict=True), **style, label=label(spec))
            ax.set_title(term, fontsize=10)
            ax.set_xlabel("x typical value")
            ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
        for ax in axes[:, 0]:
            ax.set_ylabel("median RMS position error [mm]")
        last = axes.flat[-1]
        last.axis("off")
        handles, labels = axes.flat[0].get_legend_handles_labels()
        last.legend(handles, labels, loc="center", title="controller")
        fig.suptitle(f"{env_id}: test suite, kinematic backend, each realism term alone")
        fig.tight_layout()
        path = out / f"robustness_{env_id}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def write_section(path: pathlib.Path, lines: list[str]) -> None:
    """Put the study's section (``render``'s ``lines``) in place of the one in the Markdown file ``path``.

    The section lies inside the generated block of the repository's RESULTS.md (``baselines/results.py``
    renders the same lines), from its heading to the next ``##`` heading or ``<!--`` marker; rewriting it alone
    spares the rest of that script's evaluations. A file without the section gets it at its end.
    """
    path = pathlib.Path(path)
    text = path.read_text().splitlines() if path.is_file() else []
    block = "\n".join(lines).split("\n")  # split, not splitlines: the blank line that ends the section stays
    heading = block[0]
    if heading in text:
        start = text.index(heading)
        end = next((i for i in range(start + 1, len(text)) if text[i].startswith(("## ", "<!-- "))), len(text))
        text[start:end] = block
    else:
        text += ["", *block]
    path.write_text("\n".join(text) + "\n")


def write(data: dict, out: pathlib.Path, results_md: pathlib.Path, json_too: bool = True) -> None:
    """Write the study's files into ``out`` and its section into the Markdown file ``results_md``.

    Args:
        data: The study.
        out: The folder of ``robustness.json`` (unless ``json_too`` is False), ``robustness.csv`` and the plots.
        results_md: The Markdown file whose section is rewritten (``write_section``).
        json_too: Write the JSON as well (False: the files drawn again from a stored study).
    """
    out.mkdir(parents=True, exist_ok=True)
    if json_too:
        (out / "robustness.json").write_text(json.dumps(data, indent=1) + "\n")
    write_csv(data, out / "robustness.csv")
    for path in plot(data, out):
        print(f"wrote {path}")
    write_section(results_md, render(data))
    print(f"wrote {out / 'robustness.csv'} and the section of {results_md}")

