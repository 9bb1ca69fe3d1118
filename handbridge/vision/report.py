"""The evaluation as pictures: error densities per finger and per axis, error over time,
DTW against ICP, and one HTML page that shows them with the table (thesis chapter 6).

Input is what ``handbridge eval`` measures: per sequence and matching method, the table
row (`handbridge.evaluation.evaluate_sequence`) and every frame's tip errors, a
(T, 5, 3) array [m] in the left camera frame with NaN where a tip was not measured.
Densities pool the measured tips of every sequence; the x, y, z axes are the left
camera's (x right, y down, z forward: depth).

matplotlib is optional: the ``[report]`` extra.
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from handbridge.errors import ConfigError

FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")
METHOD_COLORS: dict[str, str] = {"dtw": "#1f77b4", "icp": "#d62728"}
METHOD_STYLES: dict[str, str] = {"dtw": "-", "icp": "--"}
"""Line styles: dashed ICP stays visible where it coincides with DTW."""
PLOTS: tuple[str, ...] = (
    "tip_error_density_fingers.png",
    "tip_error_density_axes.png",
    "tip_error_over_time.png",
    "dtw_vs_icp.png",
)
"""The files `write_report` makes besides ``index.html``."""
Errors = Mapping[tuple[str, str], np.ndarray]
"""(sequence, method) -> (T, 5, 3) tip errors [m], NaN where not measured."""


def require_matplotlib() -> None:
    """Raise a `ConfigError` naming the extra when matplotlib is not installed."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ConfigError(
            "--report needs matplotlib, which is not installed; install the report extra: "
            "pip install 'handbridge[report]'"
        ) from None


def _figure(width: float, height: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=110, layout="constrained")


def _methods(errors: Errors) -> list[str]:
    return sorted({m for _, m in errors})


def _pooled(errors: Errors, method: str) -> np.ndarray:
    parts = [e for (_, m), e in errors.items() if m == method and len(e)]
    return np.concatenate(parts) if parts else np.zeros((0, 5, 3))  # (N, 5, 3)


def _density(ax: Any, values: Mapping[str, np.ndarray], bins: np.ndarray, xlabel: str) -> None:
    for method, v in values.items():
        v = v[np.isfinite(v)]
        if len(v) == 0:
            continue
        hist, edges = np.histogram(v, bins=bins, density=True)
        ax.stairs(
            hist,
            edges,
            color=METHOD_COLORS.get(method),
            linestyle=METHOD_STYLES.get(method, "-"),
            label=f"{method} (n={len(v)})",
        )
    ax.set_xlabel(xlabel)
    ax.set_ylabel("density [1/mm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def _bins(values: Sequence[np.ndarray], signed: bool) -> np.ndarray:
    finite = [v[np.isfinite(v)] for v in values]
    allv = np.concatenate(finite) if finite else np.zeros(0)
    if len(allv) == 0:
        return np.linspace(-1, 1, 11) if signed else np.linspace(0, 1, 11)
    hi = float(np.percentile(np.abs(allv), 99)) or 1.0
    return np.linspace(-hi, hi, 41) if signed else np.linspace(0, hi, 31)


def plot_finger_densities(errors: Errors, path: Path) -> None:
    """Density of the 3D tip error [mm], one panel per finger, one curve per method."""
    methods = _methods(errors)
    norms = {m: np.linalg.norm(_pooled(errors, m), axis=2) * 1e3 for m in methods}  # (N, 5)
    bins = _bins([n.ravel() for n in norms.values()], signed=False)
    fig = _figure(13, 3.2)
    axes = fig.subplots(1, 5, sharey=True)
    for f, (ax, finger) in enumerate(zip(axes, FINGERS, strict=True)):
        _density(ax, {m: n[:, f] for m, n in norms.items()}, bins, "tip error [mm]")
        ax.set_title(finger)
    fig.suptitle("fingertip error density per finger (measured tips, all sequences)")
    fig.savefig(path)


def plot_axis_densities(errors: Errors, path: Path) -> None:
    """Density of the signed tip error [mm] along x, y, z of the left camera."""
    methods = _methods(errors)
    pooled = {m: _pooled(errors, m) * 1e3 for m in methods}
    fig = _figure(11, 3.2)
    axes = fig.subplots(1, 3, sharey=True)
    for a, (ax, name) in enumerate(zip(axes, ("x (right)", "y (down)", "z (depth)"), strict=True)):
        values = {m: p[:, :, a].ravel() for m, p in pooled.items()}
        _density(ax, values, _bins(list(values.values()), signed=True), f"error along {name} [mm]")
    fig.suptitle("fingertip error density per axis (left camera frame, all fingers)")
    fig.savefig(path)


def plot_error_over_time(errors: Errors, path: Path) -> None:
    """Median 3D error of the measured tips per frame [mm], one panel per sequence."""
    sequences = sorted({s for s, _ in errors})
    cols = min(3, len(sequences)) or 1
    rows = max(1, -(-len(sequences) // cols))
    fig = _figure(4.2 * cols, 2.8 * rows)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    for ax, seq in zip(axes, sequences, strict=False):
        for (s, m), e in sorted(errors.items()):
            if s != seq or not len(e):
                continue
            norms = np.linalg.norm(e, axis=2) * 1e3  # (T, 5)
            has = np.isfinite(norms).any(axis=1)
            median = np.full(len(norms), np.nan)
            median[has] = np.nanmedian(norms[has], axis=1)
            style = METHOD_STYLES.get(m, "-")
            ax.plot(np.arange(len(median)), median, style, color=METHOD_COLORS.get(m), label=m)
        if not any(np.isfinite(e).any() for (s, _), e in errors.items() if s == seq):
            ax.text(0.5, 0.5, "no tip measured", ha="center", va="center", transform=ax.transAxes)
        ax.set_title(seq, fontsize=9)
        ax.set_xlabel("frame")
        ax.set_ylabel("median tip error [mm]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[len(sequences) :]:
        ax.set_visible(False)
    fig.suptitle("fingertip error over time (gaps: no tip measured)")
    fig.savefig(path)


def plot_dtw_vs_icp(rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    """Per sequence and method: median and p90 tip error [mm], median time per pair [ms]."""
    sequences = sorted({str(r["sequence"]) for r in rows})
    methods = sorted({str(r["method"]) for r in rows})
    width = 0.8 / max(1, len(methods))
    x = np.arange(len(sequences))
    fig = _figure(max(9.0, 2.2 * len(sequences) + 3), 3.8)
    err_ax, time_ax = fig.subplots(1, 2)
    for k, method in enumerate(methods):
        by_seq = {str(r["sequence"]): r for r in rows if r["method"] == method}

        def column(key: str, by_seq: Mapping[str, Mapping[str, Any]] = by_seq) -> np.ndarray:
            values = [by_seq.get(s, {}).get(key) for s in sequences]
            return np.array([np.nan if v is None else float(v) for v in values])

        med, p90, ms = column("tip_median_mm"), column("tip_p90_mm"), column("time_ms_median")
        pos = x + (k - (len(methods) - 1) / 2) * width
        color = METHOD_COLORS.get(method)
        err_ax.bar(pos, med, width, color=color, label=f"{method}")
        whisker = np.where(np.isfinite(p90 - med), np.maximum(p90 - med, 0), 0)
        err_ax.errorbar(pos, med, yerr=[np.zeros_like(med), whisker], fmt="none",
                        ecolor="black", capsize=3, lw=0.8)  # fmt: skip
        time_ax.bar(pos, ms, width, color=color, label=f"{method}")
        for p, m in zip(pos, med, strict=True):
            if not np.isfinite(m):
                err_ax.text(p, 0, "n/a", ha="center", va="bottom", fontsize=7)
    for ax, label in (
        (err_ax, "tip error [mm] (bar: median, whisker: p90)"),
        (time_ax, "time per stereo pair [ms] (median)"),
    ):
        ax.set_xticks(x, sequences, rotation=20, ha="right", fontsize=8)
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("stereo contour matching: DTW against affine ICP")
    fig.savefig(path)


_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("sequence", "sequence", "{}"),
    ("method", "method", "{}"),
    ("frames", "frames", "{}"),
    ("tip_median_mm", "tip median [mm]", "{:.2f}"),
    ("tip_p90_mm", "tip p90 [mm]", "{:.2f}"),
    ("tip_x_mm", "x [mm]", "{:.2f}"),
    ("tip_y_mm", "y [mm]", "{:.2f}"),
    ("tip_z_mm", "z [mm]", "{:.2f}"),
    ("tips_measured", "tips measured", "{}"),
    ("tips_lost", "tips lost", "{}"),
    ("palm_deg_median", "palm [deg]", "{:.2f}"),
    ("joint_deg_median", "joints [deg]", "{:.2f}"),
    ("time_ms_median", "time [ms]", "{:.1f}"),
)


def _cell(value: Any, fmt: str) -> str:
    if value is None:
        return "-"
    return html.escape(fmt.format(value))


def html_table(columns: Sequence[tuple[str, str, str]], rows: Sequence[Mapping[str, Any]]) -> str:
    """``rows`` as an HTML table under ``columns`` (key, title, format; a missing value: -)."""
    head = "".join(f"<th>{html.escape(title)}</th>" for _, title, _ in columns)
    body = "".join(
        "<tr>" + "".join(f"<td>{_cell(r.get(k), f)}</td>" for k, _, f in columns) + "</tr>"
        for r in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


def write_page(
    out: Path, title: str, heading: str, img_style: str, intro: str, content: str, table_text: str
) -> Path:
    """``out``/index.html: a report page (``intro`` and ``content`` are HTML; ``table_text``
    the table as printed, escaped here); its path."""
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>body{{font-family:sans-serif;margin:2em;max-width:1400px}}
table{{border-collapse:collapse;font-size:13px}}td,th{{border:1px solid #ccc;padding:3px 6px;
text-align:right}}{img_style}</style></head><body>
<h1>{heading}</h1>
<p>{intro}</p>
{content}
<h2>table as printed</h2><pre>{html.escape(table_text)}</pre>
</body></html>
"""
    index = out / "index.html"
    index.write_text(page)
    return index


def report_dir(out_dir: str | Path, rows: Sequence[object]) -> Path:
    """``out_dir``, made, once matplotlib is there and there are ``rows`` to report.

    Raises:
        ConfigError: matplotlib missing (names the extra), nothing evaluated.
    """
    require_matplotlib()
    if not rows:
        raise ConfigError("nothing was evaluated; no report to write")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_report(
    out_dir: str | Path,
    rows: Sequence[Mapping[str, Any]],
    errors: Errors,
    table_text: str = "",
) -> Path:
    """Write the four plots (`PLOTS`) and ``index.html`` into ``out_dir``; the page's path.

    Raises:
        ConfigError: matplotlib missing (names the extra), nothing evaluated.
    """
    out = report_dir(out_dir, rows)
    plot_finger_densities(errors, out / PLOTS[0])
    plot_axis_densities(errors, out / PLOTS[1])
    plot_error_over_time(errors, out / PLOTS[2])
    plot_dtw_vs_icp(rows, out / PLOTS[3])
    captions = (
        "Fingertip error density per finger (3D distance to ground truth, measured tips).",
        "Fingertip error density per axis of the left camera (signed).",
        "Median fingertip error per frame, each sequence (ICP dashed: it lies on DTW where "
        "both give the same tips).",
        "DTW against affine ICP: median (bar) and p90 (whisker) tip error, and time per "
        "stereo pair, per sequence (n/a: no tip measured).",
    )
    figures = "".join(
        f'<figure><img src="{name}" alt="{html.escape(caption)}">'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        for name, caption in zip(PLOTS, captions, strict=True)
    )
    return write_page(
        out,
        "handbridge evaluation",
        "handbridge evaluation (thesis chapter 6)",
        "img{max-width:100%}figure{margin:1.5em 0}",
        "Synthetic renders with exact ground truth; errors of the tips the tracker reports as\n"
        "measured, in the left camera frame. Units: mm, degrees, ms per stereo pair (medians).",
        f"{html_table(_COLUMNS, rows)}\n{figures}",
        table_text,
    )


__all__ = [
    "PLOTS",
    "Errors",
    "html_table",
    "plot_axis_densities",
    "plot_dtw_vs_icp",
    "plot_error_over_time",
    "plot_finger_densities",
    "report_dir",
    "require_matplotlib",
    "write_page",
    "write_report",
]
