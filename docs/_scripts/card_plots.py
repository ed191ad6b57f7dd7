"""The agent cards' figures, drawn as SVG from the stored numbers at build time (no plotting library needed).

* ``episodes_svg``: the per-episode RMS position errors of each stored evaluation on one logarithmic axis, a band
  each: a dot per episode (red: a hard reference, as the evaluation's own distribution plots colour them), the
  quartiles' box, the median's tick and, dashed, the best controller's median on the same table.
* ``curve_svg``: validation errors against training steps, a line per seed, the chosen checkpoint ringed.

The files are plain SVG 1.1 with a ``viewBox``: the site scales them to its column, and they stay sharp.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass, field

WIDTH = 720
LEFT = 230  # the bands' labels
RIGHT = 16
TOP = 10
BAND = 34
AXIS = 40  # the axis, its tick labels and its title
COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#17becf")
HARD = "#d62728"
FLOOR = 1e-12  # an error of 0 still has a place on a log axis


@dataclass
class Band:
    """One evaluation's episodes: its label, (RMS error [m], hard reference) each, the reference line's value."""

    label: str
    episodes: list[tuple[float, bool]]
    reference: float | None = None
    note: str = ""  # under the label: what the band is (n, median)
    extra: dict = field(default_factory=dict)


def _decades(values: list[float]) -> tuple[int, int]:
    low = math.floor(math.log10(max(min(values), FLOOR)))
    high = math.ceil(math.log10(max(max(values), FLOOR)))
    return low, max(high, low + 1)


def _mm(exponent: int) -> str:
    """A decade's tick label in mm (the values are metres)."""
    value = 10.0 ** (exponent + 3)
    return f"{value:g}"


def _text(x: float, y: float, text: str, size: int = 12, anchor: str = "start", colour: str = "#222",
          extra: str = "") -> str:
    return (f'<text x="{x:.1f}" y="{y:.1f}" font-size="{size}" text-anchor="{anchor}" fill="{colour}"{extra}>'
            f"{html.escape(text)}</text>")


def _svg(height: float, body: list[str], title: str) -> str:
    return "\n".join([
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{height:.0f}" '
        f'viewBox="0 0 {WIDTH} {height:.0f}" font-family="sans-serif">',
        f"<title>{html.escape(title)}</title>",
        f'<rect width="{WIDTH}" height="{height:.0f}" fill="white"/>', *body, "</svg>", ""])


def quantile(values: list[float], q: float) -> float:
    """The q-quantile of ``values``, linear between the order statistics (numpy's default)."""
    ordered = sorted(values)
    at = q * (len(ordered) - 1)
    below = math.floor(at)
    above = min(below + 1, len(ordered) - 1)
    return ordered[below] + (ordered[above] - ordered[below]) * (at - below)


def episodes_svg(bands: list[Band], title: str) -> str:
    """The bands' per-episode errors on one log axis (mm), as an SVG document."""
    values = [max(v, FLOOR) for band in bands for v, _ in band.episodes]
    values += [band.reference for band in bands if band.reference]
    low, high = _decades(values)
    span = WIDTH - LEFT - RIGHT

    def x(value: float) -> float:
        return LEFT + (math.log10(max(value, FLOOR)) - low) / (high - low) * span

    height = TOP + BAND * len(bands) + AXIS
    body = []
    for exponent in range(low, high + 1):  # a grid line and a label each decade
        body.append(f'<line x1="{x(10.0 ** exponent):.1f}" y1="{TOP}" x2="{x(10.0 ** exponent):.1f}" '
                    f'y2="{TOP + BAND * len(bands)}" stroke="#ddd"/>')
        body.append(_text(x(10.0 ** exponent), TOP + BAND * len(bands) + 16, _mm(exponent), 11, "middle"))
    body.append(_text(LEFT + span / 2, height - 6, "per-episode RMS position error [mm], log scale", 12, "middle"))
    for i, band in enumerate(bands):
        middle = TOP + BAND * i + BAND / 2
        body.append(_text(LEFT - 8, middle - 2, band.label, 12, "end"))
        if band.note:
            body.append(_text(LEFT - 8, middle + 11, band.note, 10, "end", "#666"))
        errors = [v for v, _ in band.episodes]
        if len(errors) >= 2:
            q1, q2, q3 = (quantile(errors, q) for q in (0.25, 0.5, 0.75))
            body.append(f'<rect x="{x(q1):.1f}" y="{middle - 9:.1f}" width="{max(x(q3) - x(q1), 1):.1f}" '
                        'height="18" fill="#eef" stroke="#99a"/>')
            body.append(f'<line x1="{x(q2):.1f}" y1="{middle - 11:.1f}" x2="{x(q2):.1f}" y2="{middle + 11:.1f}" '
                        'stroke="black" stroke-width="2"/>')
        for j, (value, hard) in enumerate(band.episodes):
            # A fixed jitter (the golden ratio's fractions): the same figure at every build.
            dy = ((j * 0.6180339887) % 1.0 - 0.5) * (BAND * 0.55)
            body.append(f'<circle cx="{x(value):.1f}" cy="{middle + dy:.1f}" r="2.3" '
                        f'fill="{HARD if hard else COLOURS[0]}" fill-opacity="0.7"/>')
        if band.reference:
            body.append(f'<line x1="{x(band.reference):.1f}" y1="{middle - 14:.1f}" x2="{x(band.reference):.1f}" '
                        f'y2="{middle + 14:.1f}" stroke="#444" stroke-dasharray="3,2"/>')
    return _svg(height, body, title)


def curve_svg(curves: dict[str, list[tuple[int, float]]], chosen: dict[str, int], title: str,
              ylabel: str = "validation median RMS position error [mm]") -> str:
    """Validation errors [m] against steps, a line per seed (``curves``), each ``chosen`` step ringed."""
    points = [p for curve in curves.values() for p in curve]
    low, high = _decades([max(v, FLOOR) for _, v in points])
    steps = max(max(s for s, _ in points), 1)
    left, bottom, plot_h = 70, 44, 220
    span = WIDTH - left - RIGHT
    height = TOP + plot_h + bottom + 18 * len(curves)

    def xy(step: int, value: float) -> tuple[float, float]:
        fraction = (math.log10(max(value, FLOOR)) - low) / (high - low)
        return left + step / steps * span, TOP + plot_h * (1 - fraction)

    body = [f'<rect x="{left}" y="{TOP}" width="{span}" height="{plot_h}" fill="none" stroke="#999"/>']
    for exponent in range(low, high + 1):
        _, y = xy(0, 10.0 ** exponent)
        body += [f'<line x1="{left}" y1="{y:.1f}" x2="{left + span}" y2="{y:.1f}" stroke="#ddd"/>',
                 _text(left - 6, y + 4, _mm(exponent), 11, "end")]
    for k in range(5):
        step = steps * k / 4
        body.append(_text(left + span * k / 4, TOP + plot_h + 16, f"{step:,.0f}", 11, "middle"))
    body.append(_text(left + span / 2, TOP + plot_h + 34, "training steps (students: expert labels)", 12, "middle"))
    body.append(_text(14, TOP + plot_h / 2, ylabel, 11, "middle",
                      extra=f' transform="rotate(-90 14 {TOP + plot_h / 2:.0f})"'))
    for i, (name, curve) in enumerate(curves.items()):
        colour = COLOURS[i % len(COLOURS)]
        path = " ".join(f"{x:.1f},{y:.1f}" for x, y in (xy(s, v) for s, v in curve))
        body.append(f'<polyline points="{path}" fill="none" stroke="{colour}" stroke-width="1.5"/>')
        if name in chosen:
            value = next((v for s, v in curve if s == chosen[name]), None)
            if value is not None:
                cx, cy = xy(chosen[name], value)
                body.append(f'<circle cx="{cx:.1f}" cy="{cy:.1f}" r="5" fill="none" stroke="{colour}" '
                            'stroke-width="2"/>')
        legend_y = TOP + plot_h + bottom + 14 + 18 * i
        body += [f'<line x1="{left}" y1="{legend_y - 4}" x2="{left + 24}" y2="{legend_y - 4}" stroke="{colour}" '
                 'stroke-width="2"/>', _text(left + 30, legend_y, name + (" (chosen)" if name in chosen else ""))]
    return _svg(height, body, title)
