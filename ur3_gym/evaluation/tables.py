"""The evaluation's Markdown tables and their cells: the per-policy table of a fixed suite, a held-out suite's.

``markdown_table`` writes ``results.md``'s tables from the records, ``suite_table`` a held-out suite's with
its confidence intervals; ``step_cell``, ``ci_cell``, ``rate_cell`` and ``format_number`` are the cells the
leaderboard and the results pages write too.
"""

from __future__ import annotations

import json

import numpy as np

__all__ = ["ci_cell", "format_number", "markdown_table", "rate_cell", "step_cell", "suite_table"]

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
