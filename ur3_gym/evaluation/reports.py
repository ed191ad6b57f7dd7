"""The evaluation's report files: the summary, CSV files, plots, and their all-or-nothing writing.

The Markdown tables are ``ur3_gym.evaluation.tables``'s (re-exported here, where the results scripts import
them from).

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
from dataclasses import dataclass

import numpy as np

from ur3_gym.evaluation.tables import ci_cell, format_number, markdown_table, rate_cell, step_cell, suite_table
from ur3_gym.records import EpisodeRecord, RunFolder, SuiteRecord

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
    RunFolder.CONFIG: "a train.py run",
    RunFolder.STATUS: "a train.py run",
    "sweep.json": "a sweep (baselines/sweep.py)",
    "leaderboard.json": "a leaderboard (baselines/leaderboard.py)",
}


@dataclass(frozen=True, eq=False)
class _StoredStates:
    """An episode's states as its ``steps/*.csv`` holds them: the ``EpisodeRecord`` fields that the plots read."""

    t: np.ndarray
    q: np.ndarray
    position_error: np.ndarray
    orientation_error: np.ndarray
    desired_position: np.ndarray
    position: np.ndarray


def _write_steps_csv(path: pathlib.Path, ep: EpisodeRecord) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            ["t", *[f"q{i + 1}" for i in range(6)], "position_error_m", "orientation_error_rad"]
            + ["desired_x", "desired_y", "desired_z", "x", "y", "z"]
        )
        for i in range(len(ep.t)):
            w.writerow(
                [f"{ep.t[i]:.6g}", *(f"{v:.9g}" for v in ep.q[i])]
                + [f"{ep.position_error[i]:.9g}", f"{ep.orientation_error[i]:.9g}"]
                + [f"{v:.9g}" for v in ep.desired_position[i]]
                + [f"{v:.9g}" for v in ep.position[i]]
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


def _episode_figure(ep: EpisodeRecord | _StoredStates, title: str):
    """Joint angles, tracking errors and the 3-D path (equal-aspect) of one episode."""
    plt = pyplot()
    fig = plt.figure(figsize=(15, 4.8))
    ax = fig.add_subplot(1, 3, 1)
    ax.plot(ep.t, np.degrees(ep.q))
    ax.set(xlabel="t [s]", ylabel="joint angle [deg]", title="joint angles")
    _legend_outside(ax, ax.get_lines(), [f"q{i + 1}" for i in range(6)], where="below", ncol=6)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(1, 3, 2)
    ax.plot(ep.t[1:], ep.position_error[1:] * 1e3, color="tab:blue")
    ax.set(xlabel="t [s]", title="tracking errors")
    ax.set_ylabel("position error [mm]", color="tab:blue")  # the axis colours say which curve is which
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(ep.t[1:], np.degrees(ep.orientation_error[1:]), color="tab:orange")
    ax2.set_ylabel("orientation error [deg]", color="tab:orange")
    ax = fig.add_subplot(1, 3, 3, projection="3d")
    d, p = ep.desired_position, ep.position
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


def _comparison_figure(runs: list[tuple[str, EpisodeRecord | _StoredStates]], title: str):
    """Position and orientation errors of several policies on one episode; one legend, right of both."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(13, 4))
    for i, (label, ep) in enumerate(runs):
        style = _overlap_style(i, len(runs))
        axes[0].semilogy(ep.t[1:], np.maximum(ep.position_error[1:] * 1e3, 1e-9), label=label, **style)
        axes[1].semilogy(ep.t[1:], np.maximum(np.degrees(ep.orientation_error[1:]), 1e-9), label=label, **style)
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
    first_episodes: list[tuple],
    plots: bool,
    suite: str = "fixed",
    labels: dict[str, str] | None = None,
) -> None:
    """The steps CSV and plots of one (environment, backend, suite): ``first_episodes`` is [(spec, episode), ...].

    An episode is its ``EpisodeRecord`` (or, redrawn from a report, the states its steps file holds).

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


def _read_steps(path: pathlib.Path) -> _StoredStates:
    """An episode's states as ``run_episode`` records them, from its ``steps/*.csv``."""
    with path.open() as f:
        rows = list(csv.DictReader(f))

    def col(*names):
        return np.array([[float(r[n]) for n in names] for r in rows])

    return _StoredStates(
        t=col("t")[:, 0],
        q=col(*[f"q{i + 1}" for i in range(6)]),
        position_error=col("position_error_m")[:, 0],
        orientation_error=col("orientation_error_rad")[:, 0],
        desired_position=col("desired_x", "desired_y", "desired_z"),
        position=col("x", "y", "z"),
    )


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


def write_report(folder: pathlib.Path, suite: dict, records: list[SuiteRecord], episode_rows: list[dict]) -> None:
    """``summary.json`` (``{"suite": ..., "records": [...]}``), ``episodes.csv`` and ``results.md`` in ``folder``."""
    records = [record.to_json() for record in records]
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
