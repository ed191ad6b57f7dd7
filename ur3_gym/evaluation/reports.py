"""The evaluation's report files: Markdown tables, CSV files, plots, and their all-or-nothing writing.

``write_report`` writes every file into a temporary folder beside ``out`` and moves the finished files into
``out`` only at the end: a failed evaluation leaves ``out`` as it was, and a new evaluation replaces every
file of the earlier one (no stale plots or steps).
"""

from __future__ import annotations

import contextlib
import csv
import json
import pathlib
import shutil
import tempfile
from collections.abc import Iterator

import numpy as np

__all__ = ["REPORT_ENTRIES", "markdown_table", "pyplot", "staged_report", "write_combination", "write_report"]

# What an evaluation owns in its output folder; anything else there is left alone.
REPORT_ENTRIES = ("summary.json", "episodes.csv", "results.md", "steps", "plots")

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


def _suite_line(suite: dict) -> str:
    versions = ", ".join(f"{name} {version or 'not installed'}" for name, version in suite["versions"].items())
    first, last = suite["seeds"]
    reference = suite.get("reference") or "the env's (env kwargs)"
    return (
        f"Suite: {suite['episodes']} episode(s) per combination, reset seeds {first}..{last}, "
        f"reference {reference}; {versions}.\n"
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
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        groups.setdefault((r["env_id"], r["sim"]), []).append(r)
    for (env_id, sim), rows in groups.items():
        out.append(f"### {env_id}, {sim} backend ({rows[0]['episodes']} episode(s) each)\n")
        if "env_kwargs" in rows[0]:
            kwargs = ", ".join(f"{k}={v}" for k, v in rows[0]["env_kwargs"].items())
            out.append(f"env kwargs: {kwargs}\n")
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


def pyplot():
    """The ``matplotlib.pyplot`` module on the Agg backend; ImportError naming the extra when matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:
        raise ImportError('plots need matplotlib: pip install "ur3-gym[plot]" (or pass --no-plots)') from err
    return plt


def _plot_episode(path: pathlib.Path, ep: dict, title: str) -> None:
    plt = pyplot()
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
    plt = pyplot()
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


def write_combination(folder: pathlib.Path, env_id: str, sim: str, first_episodes: list, plots: bool) -> None:
    """The steps CSV and plots of one (environment, backend): ``first_episodes`` is [(spec, episode), ...]."""
    stem = f"{env_id}_{sim}"
    (folder / "steps").mkdir(exist_ok=True)
    for spec, ep in first_episodes:
        _write_steps_csv(folder / "steps" / f"{stem}_{spec.slug}.csv", ep)
    if not plots:
        return
    (folder / "plots").mkdir(exist_ok=True)
    for spec, ep in first_episodes:
        _plot_episode(folder / "plots" / f"{stem}_{spec.slug}.png", ep, f"{env_id}, {sim}: {spec.text}")
    _plot_comparison(
        folder / "plots" / f"{stem}_comparison.png",
        [(s.text, ep) for s, ep in first_episodes],
        f"{env_id}, {sim} backend: tracking errors",
    )


def write_report(folder: pathlib.Path, suite: dict, records: list[dict], episode_rows: list[dict]) -> None:
    """``summary.json`` (``{"suite": ..., "records": [...]}``), ``episodes.csv`` and ``results.md`` in ``folder``."""
    (folder / "summary.json").write_text(json.dumps({"suite": suite, "records": records}, indent=2))
    with (folder / "episodes.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(episode_rows[0]))
        writer.writeheader()
        writer.writerows(episode_rows)
    (folder / "results.md").write_text(markdown_table(records, suite))


@contextlib.contextmanager
def staged_report(out: pathlib.Path) -> Iterator[pathlib.Path]:
    """A temporary folder beside ``out`` to write the report into; moved into ``out`` when the block succeeds.

    On success every entry of ``REPORT_ENTRIES`` in ``out`` is replaced by the staged one, or removed when the
    new report has none (no plots with ``--no-plots``); other files in ``out`` stay. On failure the staged
    folder is deleted and ``out`` is untouched.

    Raises:
        ValueError: ``out`` exists and is not a folder.
    """
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r}: exists and is not a folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = pathlib.Path(tempfile.mkdtemp(prefix=f".{out.name}.staging-", dir=out.parent))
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
    finally:
        shutil.rmtree(staging)
