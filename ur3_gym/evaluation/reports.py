"""The evaluation's report files: Markdown tables, CSV files, plots, and their all-or-nothing writing.

``write_report`` writes every file into a temporary folder beside ``out`` and moves the finished files into
``out`` only at the end: a failed evaluation leaves ``out`` as it was, and a new evaluation replaces every
file of the earlier one (no stale plots or steps). ``check_out`` tells, before any work, whether that will be
possible: ``out`` a folder (or not there yet), writable, and not another tool's folder.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import pathlib
import re
import shutil
import tempfile
from collections.abc import Iterator

import numpy as np

__all__ = [
    "FOREIGN_MARKERS",
    "REPORT_ENTRIES",
    "check_out",
    "ci_cell",
    "equal_aspect_3d",
    "format_number",
    "markdown_table",
    "pyplot",
    "rate_cell",
    "replot_report",
    "staged_report",
    "step_cell",
    "suite_table",
    "write_combination",
    "write_generated_section",
    "write_report",
    "write_suite_plots",
]

# What an evaluation owns in its output folder; anything else there is left alone.
REPORT_ENTRIES = ("summary.json", "episodes.csv", "results.md", "steps", "plots")
# Files that mark another tool's folder, and that tool: an evaluation does not write into one unless told to.
FOREIGN_MARKERS = {
    "config.yaml": "a train.py run",
    "status.json": "a train.py run",
    "sweep.json": "a sweep (baselines/sweep.py)",
    "leaderboard.json": "a leaderboard (baselines/leaderboard.py)",
}

_TABLE_COLUMNS = (
    ("policy", "policy", "{}"),
    ("RMS pos [mm]", "rms_position_error_m", "mm"),
    ("max pos [mm]", "max_position_error_m", "mm"),
    ("final pos [mm]", "final_position_error_m", "mm"),
    ("RMS ori [deg]", "rms_orientation_error_rad", "deg"),
    ("max ori [deg]", "max_orientation_error_rad", "deg"),
    ("step mean [us]", "mean_step_time_s", "us"),
    ("step p50 / p99 [us]", "p50_step_time_s", "p50/p99"),
    ("min manip.", "min_manipulability", "{:.2e}"),
    ("saturated steps", "saturation_steps", "{}"),
    ("limit hits", "joint_limit_hits", "{}"),
    ("return", "mean_return", "{:.3f}"),
    ("success", "success_rate", "{:.0%}"),
)


def _cell(value, fmt: str) -> str:
    if fmt == "mm":
        return format_number(value * 1e3)
    if fmt == "deg":
        return format_number(np.degrees(value))
    if fmt == "us":
        return f"{value * 1e6:.0f}"
    return fmt.format(value)


def step_cell(record: dict) -> str:
    """``p50 / p99`` of a record's (or a leaderboard row's) step times in microseconds, or ``-`` without them.

    Records written before the percentiles were kept have only the mean (and p95): their cell is ``-``.
    """
    p50, p99 = record.get("p50_step_time_s"), record.get("p99_step_time_s")
    if p50 is None or p99 is None:
        return "-"
    return f"{p50 * 1e6:.0f} / {p99 * 1e6:.0f}"


def format_number(x: float) -> str:
    """``x`` as the tables print it: fixed-point where readable, scientific for the tiny errors of exact trackers."""
    return f"{x:.3f}" if x == 0 or abs(x) >= 1e-3 else f"{x:.1e}"


def _suite_line(suite: dict) -> str:
    versions = ", ".join(f"{name} {version or 'not installed'}" for name, version in suite["versions"].items()
                         if name != "torch_threads")  # fmt: skip
    threads = suite["versions"].get("torch_threads")
    first, last = suite["seeds"]
    reference = suite.get("reference") or "the env's (env kwargs)"
    held_out = [name for name in suite.get("suites", ["fixed"]) if name != "fixed"]
    extra = ""
    if held_out:
        size = suite.get("suite_size") or "all"
        extra = (
            f"; held-out suites {', '.join(held_out)} ({size} references each, suite versions "
            + ", ".join(f"{env_id} v{v}" for env_id, v in suite.get("suite_versions", {}).items())
            + ")"
        )
    return (
        f"Suite: {suite['episodes']} episode(s) per combination, reset seeds {first}..{last}, "
        f"reference {reference}{extra}; {versions}."
        + (f" Step times: the policy's compute per control step, one observation at a time (batch size 1), torch on "
           f"{threads} thread{'s' * (threads > 1)}." if threads else "")
        + "\n"
    )


def markdown_table(records: list[dict], suite: dict | None = None) -> str:
    """Markdown tables of evaluation records, one per (environment, backend).

    Each table's header names the resolved env kwargs of its environment (when the records carry them);
    with ``suite``, a first line gives the episodes, seeds, reference and versions.

    Args:
        records: Records as ``evaluate`` returns them.
        suite: The ``suite`` entry of ``summary.json``.

    Returns:
        The Markdown text.
    """
    out = [_suite_line(suite)] if suite else []
    groups: dict[tuple[str, str, str], list[dict]] = {}
    for r in records:
        groups.setdefault((r["env_id"], r["sim"], r.get("suite", "fixed")), []).append(r)
    for (env_id, sim, name), rows in groups.items():
        if name != "fixed":
            out.append(suite_table(rows))
            continue
        out.append(f"### {env_id}, {sim} backend ({rows[0]['episodes']} episode(s) each)\n")
        out += _env_kwargs_lines(rows)
        out.append("| " + " | ".join(c[0] for c in _TABLE_COLUMNS) + " |")
        out.append("|" + "---|" * len(_TABLE_COLUMNS))
        for r in rows:
            out.append("| " + " | ".join(step_cell(r) if fmt == "p50/p99" else _cell(r[key], fmt)
                                         for _, key, fmt in _TABLE_COLUMNS) + " |")  # fmt: skip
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


def pyplot():
    """The ``matplotlib.pyplot`` module on the Agg backend; ImportError naming the extra when matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:
        raise ImportError('plots need matplotlib: pip install "ur3-gym[plot]" (or pass --no-plots)') from err
    return plt


_DPI = 90  # of the saved PNGs


def _save(fig, path) -> None:
    """Save ``fig`` cropped to everything drawn, so the legends beside and below the axes are in the image."""
    fig.savefig(path, dpi=_DPI, bbox_inches="tight")
    pyplot().close(fig)


def _legend_outside(ax, handles=None, labels=None, where: str = "right", **kwargs):
    """A legend beside (``right``) or below (``below``) ``ax``, never over its curves."""
    if where == "right":
        place = {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0), "borderaxespad": 0.0}
    else:  # below the tick labels and the axis label
        place = {"loc": "upper center", "bbox_to_anchor": (0.5, -0.16), "borderaxespad": 0.0}
    args = () if handles is None else (handles, labels)
    return ax.legend(*args, **place, **{"fontsize": 7, **kwargs})


def _colour(i: int) -> str:
    return f"C{i % 10}"


def _marker(i: int) -> str:
    return ("o", "s", "^", "D")[i // 10 % 4]


def equal_aspect_3d(ax, points: np.ndarray, margin: float = 0.05, floor: float = 1e-3) -> None:
    """Equal scales on the three axes of a 3-D ``ax``: one cube of limits around the centre of ``points``.

    Matplotlib's default stretches each axis to its own data range, so that a path flat to 0.3 mm in z fills
    as much height as 100 mm in x and its tiny deviations look large. Here a millimetre is as long along z as
    along x and y. ``floor`` [data units] is the smallest half-side, for a path that stands still.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    points = points[np.isfinite(points).all(axis=1)]
    lo, hi = (points.min(axis=0), points.max(axis=0)) if len(points) else (np.zeros(3), np.zeros(3))
    centre = (lo + hi) / 2
    half = max(float((hi - lo).max()) / 2 * (1 + margin), floor)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))


def _episode_figure(ep: dict, title: str):
    """Joint angles, tracking errors and the 3-D path (equal-aspect) of one episode."""
    plt = pyplot()
    fig = plt.figure(figsize=(15, 4.8))
    ax = fig.add_subplot(1, 3, 1)
    ax.plot(ep["t"], np.degrees(ep["q"]))
    ax.set(xlabel="t [s]", ylabel="joint angle [deg]", title="joint angles")
    _legend_outside(ax, ax.get_lines(), [f"q{i + 1}" for i in range(6)], where="below", ncol=6)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(1, 3, 2)
    ax.plot(ep["t"][1:], ep["position_error"][1:] * 1e3, color="tab:blue")
    ax.set(xlabel="t [s]", title="tracking errors")
    ax.set_ylabel("position error [mm]", color="tab:blue")  # the axis colours say which curve is which
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(ep["t"][1:], np.degrees(ep["orientation_error"][1:]), color="tab:orange")
    ax2.set_ylabel("orientation error [deg]", color="tab:orange")
    ax = fig.add_subplot(1, 3, 3, projection="3d")
    d, p = ep["desired_position"], ep["position"]
    ax.plot(d[:, 0], d[:, 1], d[:, 2], "k--", label="reference")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], "tab:blue", label="achieved")
    equal_aspect_3d(ax, np.vstack([d, p]))
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]", title="path (DH base frame, equal scales)")
    ax.tick_params(labelsize=7)
    _legend_outside(ax, where="below", ncol=2)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _overlap_style(i: int, n: int) -> dict:
    """Line style of curve ``i`` of ``n`` drawn together: told apart even where two coincide.

    The curves drawn first are wider, so one that lies exactly on a later one still shows around it, and each
    has its own line style and marker, set at its own offset along the curve.
    """
    width = 1.0 + 2.0 * (n - 1 - i) / max(n - 1, 1)
    return {"color": _colour(i), "linestyle": ("-", "--", "-.", ":")[i % 4], "linewidth": width,
            "marker": ("o", "s", "^", "D", "v", "P", "X", "*")[i % 8], "markersize": 4,
            "markevery": (0.1 * i / max(n, 1), 0.1)}  # fmt: skip


def _comparison_figure(runs: list[tuple[str, dict]], title: str):
    """Position and orientation errors of several policies on one episode; one legend, right of both."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(13, 4))
    for i, (label, ep) in enumerate(runs):
        style = _overlap_style(i, len(runs))
        axes[0].semilogy(ep["t"][1:], np.maximum(ep["position_error"][1:] * 1e3, 1e-9), label=label, **style)
        axes[1].semilogy(ep["t"][1:], np.maximum(np.degrees(ep["orientation_error"][1:]), 1e-9), label=label, **style)
    axes[0].set(xlabel="t [s]", ylabel="position error [mm]")
    axes[1].set(xlabel="t [s]", ylabel="orientation error [deg]")
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    _legend_outside(axes[1])
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def unique_slugs(specs: list) -> list[str]:
    """File-name labels of ``specs``, distinct: models of the same file name are told apart by their folder.

    Each spec keeps its own ``slug`` unless another spec has the same one (``ppo:RUN_A/best_model.zip`` and
    ``ppo:RUN_B/best_model.zip``); those get ``ppo_RUN_A_best_model``, and a number if that still repeats.
    """
    first = [spec.slug for spec in specs]
    slugs = [
        re.sub(r"[^A-Za-z0-9._-]+", "_", f"{spec.name}_{spec.path.parent.name}_{spec.path.stem}")
        if first.count(slug) > 1 and spec.path is not None else slug
        for spec, slug in zip(specs, first, strict=True)
    ]  # fmt: skip
    seen: dict[str, int] = {}
    out = []
    for slug in slugs:
        seen[slug] = seen.get(slug, 0) + 1
        out.append(f"{slug}_{seen[slug]}" if slugs.count(slug) > 1 else slug)
    return out


def _label(spec, labels: dict | None) -> str:
    return (labels or {}).get(spec.text, spec.text)


def write_combination(
    folder: pathlib.Path,
    env_id: str,
    sim: str,
    first_episodes: list,
    plots: bool,
    suite: str = "fixed",
    labels: dict[str, str] | None = None,
) -> None:
    """The steps CSV and plots of one (environment, backend, suite): ``first_episodes`` is [(spec, episode), ...].

    The files of a held-out suite (its first reference) are named ``ENV_SIM_SUITE_*``; the fixed suite's keep
    the first release's names ``ENV_SIM_*``. ``labels`` maps a spec's text to how the plots name it (default
    the text).
    """
    stem = f"{env_id}_{sim}" if suite == "fixed" else f"{env_id}_{sim}_{suite}"
    (folder / "steps").mkdir(exist_ok=True)
    slugs = unique_slugs([spec for spec, _ in first_episodes])
    for slug, (_, ep) in zip(slugs, first_episodes, strict=True):
        _write_steps_csv(folder / "steps" / f"{stem}_{slug}.csv", ep)
    if not plots:
        return
    (folder / "plots").mkdir(exist_ok=True)
    for slug, (spec, ep) in zip(slugs, first_episodes, strict=True):
        fig = _episode_figure(ep, f"{env_id}, {sim}: {_label(spec, labels)}")
        _save(fig, folder / "plots" / f"{stem}_{slug}.png")
    fig = _comparison_figure(
        [(_label(spec, labels), ep) for spec, ep in first_episodes],
        f"{env_id}, {sim} backend{'' if suite == 'fixed' else f', {suite} suite reference 0'}: tracking errors",
    )
    _save(fig, folder / "plots" / f"{stem}_comparison.png")


def ci_cell(entry: dict | None, stat: str, scale: float, number=format_number) -> str:
    """``value [low, high]`` of a ``suite_statistics`` entry's ``stat`` times ``scale``, or ``-``.

    ``number`` formats each figure (default: fixed-point, scientific below 1e-3).
    """
    if entry is None:
        return "-"
    ci = entry.get(f"{stat}_ci")
    text = number(entry[stat] * scale)
    return f"{text} [{number(ci[0] * scale)}, {number(ci[1] * scale)}]" if ci else text


def rate_cell(entry: dict | None) -> str:
    """``rate [low, high]`` of a ``suite_statistics`` success entry, or ``-``."""
    if entry is None:
        return "-"
    ci = entry["ci"]
    return f"{entry['value']:.0%} [{ci[0]:.0%}, {ci[1]:.0%}]" if ci else f"{entry['value']:.0%}"


_SUITE_HEADER = (
    "policy",
    "n",
    "median RMS pos [mm]",
    "IQM RMS pos [mm]",
    "mean RMS pos [mm]",
    "median RMS ori [deg]",
    "IQM RMS ori [deg]",
    "success",
    "median max pos [mm]",
    "worst max pos [mm]",
    "step p50 / p99 [us]",
)


def _suite_row(label: str, stats: dict, step: str) -> str:
    pos, ori, mx = stats["rms_position_error_m"], stats["rms_orientation_error_rad"], stats["max_position_error_m"]
    cells = [
        label,
        str(stats["n"]),
        ci_cell(pos, "median", 1e3),
        ci_cell(pos, "iqm", 1e3),
        ci_cell(pos, "mean", 1e3),
        ci_cell(ori, "median", np.degrees(1.0)),
        ci_cell(ori, "iqm", np.degrees(1.0)),
        rate_cell(stats["success_rate"]),
        ci_cell(mx, "median", 1e3),
        "-" if mx is None else format_number(mx["worst"] * 1e3),
        step,
    ]
    return "| " + " | ".join(cells) + " |"


def _env_kwargs_lines(records: list[dict]) -> list[str]:
    """The env kwargs most records share, then each record's that differ (a model's own ``preview_steps``)."""
    if "env_kwargs" not in records[0]:
        return []
    kinds = [json.dumps(r.get("env_kwargs"), sort_keys=True, default=str) for r in records]
    first = records[max(range(len(kinds)), key=lambda i: (kinds.count(kinds[i]), -i))]["env_kwargs"]
    lines = ["env kwargs: " + ", ".join(f"{k}={v}" for k, v in first.items()) + "\n"]
    for r in records:
        diff = {k: v for k, v in r.get("env_kwargs", first).items() if first.get(k) != v}
        if diff:
            lines.append(f"{r['policy']} runs with " + ", ".join(f"{k}={v}" for k, v in diff.items()) + "\n")
    return lines


def suite_table(records: list[dict]) -> str:
    """Markdown tables of one (environment, backend, held-out suite): every reference, then the hard subset.

    Each cell gives the statistic and its 95 % bootstrap interval in brackets (``ur3_gym.evaluation.stats``).
    """
    first = records[0]
    n_hard = first["hard"]["n"]
    out = [
        f"### {first['env_id']}, {first['sim']} backend, {first['suite']} suite "
        f"({first['statistics']['n']} references, {n_hard} hard)\n"
    ]
    out += _env_kwargs_lines(records)
    head = "| " + " | ".join(_SUITE_HEADER) + " |\n|" + "---|" * len(_SUITE_HEADER)
    out += ["All references (95 % bootstrap CIs in brackets):\n", head]
    out += [_suite_row(r["policy"], r["statistics"], step_cell(r)) for r in records]
    out += ["", "Hard references (near the wrist or elbow singularity, or over the joint speed limits):\n", head]
    out += [_suite_row(r["policy"], r["hard"], "-") for r in records]
    out.append("")
    return "\n".join(out)


def _reference_policy(runs: list[tuple]) -> int:
    """Index of the best built-in controller (lowest median RMS position error), else of the first policy."""

    def median(rows):
        return float(np.median([r["rms_position_error_m"] for r in rows]))

    builtin = [i for i, (spec, _) in enumerate(runs) if spec.path is None]
    return min(builtin or range(len(runs)), key=lambda i: median(runs[i][1]))


def _suite_figures(env_id: str, sim: str, name: str, runs: list[tuple], labels: dict | None = None) -> dict:
    """{"distribution": figure, "per_reference": figure (with two policies or more)} of ``write_suite_plots``."""
    plt = pyplot()
    names = [_label(spec, labels) for spec, _ in runs]
    errs = [np.maximum([r["rms_position_error_m"] * 1e3 for r in rows], 1e-9) for _, rows in runs]
    hard = np.array([bool(r["hard"]) for r in runs[0][1]])
    fig, ax = plt.subplots(figsize=(max(6, 0.9 * len(runs) + 2), 4.5))
    ax.boxplot(errs, whis=(5, 95), showfliers=False)
    jitter = np.random.default_rng(0).uniform(-0.15, 0.15, len(hard))  # fixed: the same plot every run
    for i, e in enumerate(errs, start=1):
        ax.scatter(i + jitter[~hard], e[~hard], s=6, alpha=0.5, color="tab:blue")
        ax.scatter(i + jitter[hard], e[hard], s=10, alpha=0.8, color="tab:red")
    ax.set_yscale("log")
    ax.set_xticks(range(1, len(runs) + 1), names, rotation=25, ha="right", fontsize=7)
    ax.set(ylabel="per-episode RMS position error [mm]", title=f"{env_id}, {sim}, {name} suite (red: hard)")
    ax.grid(alpha=0.3, which="both", axis="y")
    fig.tight_layout()
    figures = {"distribution": fig}
    if len(runs) < 2:
        return figures
    ref = _reference_policy(runs)
    fig, ax = plt.subplots(figsize=(8, 5))
    others = [i for i in range(len(names)) if i != ref]
    for k, i in enumerate(others):
        ax.scatter(errs[ref], errs[i], s=10, alpha=0.7, label=names[i], color=_colour(k), marker=_marker(k))
    ax.scatter(
        errs[ref][hard],
        np.min(errs, axis=0)[hard],
        s=40,
        facecolors="none",
        edgecolors="tab:red",
        label="hard reference (lowest policy)",
    )
    lo, hi = float(np.min(errs)), float(np.max(errs))
    ax.plot([lo, hi], [lo, hi], "k--", lw=1)
    ax.set(
        xscale="log",
        yscale="log",
        xlabel=f"{names[ref]}: RMS position error [mm]",
        ylabel="other policy: RMS position error [mm]",
        title=f"{env_id}, {sim}, {name} suite\nbelow the diagonal: better than {names[ref]}",
    )
    _legend_outside(ax)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    figures["per_reference"] = fig
    return figures


def write_suite_plots(
    folder: pathlib.Path, env_id: str, sim: str, name: str, runs: list[tuple], labels: dict[str, str] | None = None
) -> None:
    """Per-episode error distributions of each policy, and each against the best classical, reference by reference.

    Args:
        folder: Report folder (plots go into ``plots/``).
        env_id: Environment id.
        sim: Backend.
        name: Suite name.
        runs: [(spec, episode rows)] of every policy on the suite.
        labels: How the plots name a spec (by its text); default the text.
    """
    (folder / "plots").mkdir(exist_ok=True)
    for kind, fig in _suite_figures(env_id, sim, name, runs, labels).items():
        _save(fig, folder / "plots" / f"{env_id}_{sim}_{name}_{kind}.png")


def _read_steps(path: pathlib.Path) -> dict:
    """An episode's time series as ``run_episode`` gives them, from its ``steps/*.csv``."""
    with path.open() as f:
        rows = list(csv.DictReader(f))

    def col(*names):
        return np.array([[float(r[n]) for n in names] for r in rows])

    return {
        "t": col("t")[:, 0],
        "q": col(*[f"q{i + 1}" for i in range(6)]),
        "position_error": col("position_error_m")[:, 0],
        "orientation_error": col("orientation_error_rad")[:, 0],
        "desired_position": col("desired_x", "desired_y", "desired_z"),
        "position": col("x", "y", "z"),
    }


def replot_report(folder: str | pathlib.Path, labels: dict[str, str] | None = None) -> list[pathlib.Path]:
    """Draw every plot of a written report again from its own files, without running anything.

    The plots come from ``summary.json`` (which combinations), ``steps/*.csv`` (each first episode) and
    ``episodes.csv`` (the held-out suites' episodes), so a report whose models are gone (a sweep's runs) gets
    today's figures, and ``labels`` (spec text -> name in the plots; default the summary's own) for them.
    ``plots/`` is replaced as a whole.

    Args:
        folder: A folder written by ``evaluate``.
        labels: How the plots name the policies.

    Returns:
        The PNG files written.
    """
    from ur3_gym.policies.specs import stored_spec

    folder = pathlib.Path(folder)
    summary = json.loads((folder / "summary.json").read_text())
    labels = labels if labels is not None else summary["suite"].get("labels") or {}
    with (folder / "episodes.csv").open() as f:
        episodes = list(csv.DictReader(f))
    combos: dict[tuple[str, str, str], list] = {}
    for r in summary["records"]:
        combos.setdefault((r["env_id"], r["sim"], r.get("suite", "fixed")), []).append(stored_spec(r["policy"]))
    staging = pathlib.Path(tempfile.mkdtemp(prefix=".replot-", dir=folder))
    try:
        for (env_id, sim, name), specs in combos.items():
            stem = f"{env_id}_{sim}" if name == "fixed" else f"{env_id}_{sim}_{name}"
            steps = [_read_steps(folder / "steps" / f"{stem}_{slug}.csv") for slug in unique_slugs(specs)]
            # (Its steps CSVs go into the staging folder and are dropped: the stored ones stay as they are.)
            write_combination(staging, env_id, sim, list(zip(specs, steps, strict=True)), True, name, labels)
            if name != "fixed":
                runs = []
                for spec in specs:
                    mine = [e for e in episodes if (e["env_id"], e["sim"], e["suite"], e["policy"]) ==
                            (env_id, sim, name, spec.text)]  # fmt: skip
                    rows = [{"rms_position_error_m": float(e["rms_position_error_m"]), "hard": e["hard"] == "True"}
                            for e in sorted(mine, key=lambda e: int(e["reference"]))]  # fmt: skip
                    runs.append((spec, rows))
                write_suite_plots(staging, env_id, sim, name, runs, labels)
        if (folder / "plots").exists():
            shutil.rmtree(folder / "plots")
        (staging / "plots").rename(folder / "plots")
    finally:
        shutil.rmtree(staging)
    return sorted((folder / "plots").glob("*.png"))


def write_report(folder: pathlib.Path, suite: dict, records: list[dict], episode_rows: list[dict]) -> None:
    """``summary.json`` (``{"suite": ..., "records": [...]}``), ``episodes.csv`` and ``results.md`` in ``folder``."""
    (folder / "summary.json").write_text(json.dumps({"suite": suite, "records": records}, indent=2))
    with (folder / "episodes.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(episode_rows[0]))
        writer.writeheader()
        writer.writerows(episode_rows)
    (folder / "results.md").write_text(markdown_table(records, suite))


def _os_reason(err: OSError) -> str:
    return err.strerror or str(err)


def _probe_writable(folder: pathlib.Path) -> None:
    """Create and remove a hidden folder in ``folder``: what the report's writing does there (OSError if not)."""
    os.rmdir(tempfile.mkdtemp(prefix=".probe-", dir=folder))


def check_out(out: str | pathlib.Path, overwrite: bool = False) -> pathlib.Path:
    """Check, before any work, that a report can be written into ``out``; nothing is left behind.

    ``out`` must be a folder or not exist yet (its missing parents are created at the end), it and the
    folder beside it that stages the files must be writable, and it must not be another tool's folder
    (``FOREIGN_MARKERS``: a ``train.py`` run, a sweep, a leaderboard), whose files an evaluation would mix
    into, unless ``overwrite``. An earlier evaluation's folder is fine: its report is replaced.

    Args:
        out: The output folder.
        overwrite: Write into another tool's folder all the same (its files stay; the report's are added).

    Returns:
        ``out`` as a path.

    Raises:
        ValueError: One of the above, naming ``--out`` and, for an OS error, its reason (``Permission
            denied``, ``Operation not permitted``, ``Not a directory``, ``Read-only file system``, ...).
    """
    out = pathlib.Path(out)
    where = f"--out {str(out)!r}"
    try:
        if out.exists() and not out.is_dir():
            raise ValueError(f"{where}: exists and is not a folder")
        if out.is_dir():
            found = [name for name in FOREIGN_MARKERS if (out / name).exists()]
            if found and not overwrite:
                tools = " and ".join(dict.fromkeys(FOREIGN_MARKERS[name] for name in found))
                raise ValueError(
                    f"{where}: holds {tools} ({', '.join(found)}), which the evaluation's files would mix into; "
                    f"choose another folder (e.g. {str(out / 'evaluation')!r}) or pass --overwrite"
                )
            probes = [out, out.parent]  # renames into out; the staging folder beside it
        else:
            base = out.parent
            while not base.exists():  # the first folder that exists: the missing ones are made in it
                base = base.parent
            if not base.is_dir():
                raise ValueError(f"{where}: {str(base)!r} is not a folder")
            probes = [base]
        for folder in dict.fromkeys(probes):
            _probe_writable(folder)
    except OSError as err:
        raise ValueError(f"{where}: cannot write there ({_os_reason(err)})") from None
    return out


@contextlib.contextmanager
def staged_report(out: pathlib.Path) -> Iterator[pathlib.Path]:
    """A temporary folder beside ``out`` to write the report into; moved into ``out`` when the block succeeds.

    On success every entry of ``REPORT_ENTRIES`` in ``out`` is replaced by the staged one, or removed when the
    new report has none (no plots with ``--no-plots``); other files in ``out`` stay. On failure the staged
    folder is deleted and ``out`` is untouched.

    Raises:
        ValueError: ``out`` exists and is not a folder.
        OSError: Writing failed (a full disk, a folder made read-only since ``check_out``); the message names
            ``--out``.
    """
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r}: exists and is not a folder")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        staging = pathlib.Path(tempfile.mkdtemp(prefix=f".{out.name}.staging-", dir=out.parent))
    except OSError as err:
        raise OSError(f"--out {str(out)!r}: cannot write there ({_os_reason(err)})") from err
    try:
        yield staging
        out.mkdir(exist_ok=True)
        trash = pathlib.Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
        try:
            for name in REPORT_ENTRIES:
                if (out / name).exists():
                    (out / name).rename(trash / name)
            for name in REPORT_ENTRIES:
                if (staging / name).exists():
                    (staging / name).rename(out / name)
        finally:
            shutil.rmtree(trash)
    except OSError as err:  # the report's own writing: say which option's folder it was
        raise OSError(f"--out {str(out)!r}: writing the report failed ({_os_reason(err)})") from err
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def write_generated_section(path: pathlib.Path, begin: str, end: str, lines: list[str], missing: str = "") -> None:
    """Put ``lines`` between the markers ``begin`` and ``end`` of the Markdown file ``path``; the rest stays.

    A file without the markers gets the section at its end; a file that does not exist starts as ``missing``.
    """
    path = pathlib.Path(path)
    text = path.read_text() if path.is_file() else missing
    block = "\n".join([begin, *lines, end])
    if begin in text and end in text:
        text = text[: text.index(begin)] + block + text[text.index(end) + len(end) :]
    else:
        text += "\n" + block + "\n"
    path.write_text(text)
