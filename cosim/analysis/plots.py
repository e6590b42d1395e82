"""PNG figures for the reports (thesis figs 3.2–3.12, 6.1–6.11): box plots, spectra, cross-spectra, solve times.

Headless (Agg) and each figure closed after saving, so a report never needs a display or leaks memory.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import LogFormatter, NullLocator

from cosim.analysis.stats import Array, minmax_indices

DPI = 90
LOG_PIXELS = 2000  # log-frequency columns a spectrum line keeps its min and max of (the figure is 900 px wide)
COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]


def _save(fig: Figure, path: Path) -> Path:
    for ax in fig.axes:  # minor ticks and mathtext labels of log axes cost most of the drawing time
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_minor_locator(NullLocator())
            if axis.get_scale() == "log":
                axis.set_major_formatter(LogFormatter())
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": 3})
    plt.close(fig)
    return path


def _subplots(nrows: int, ncols: int, width: float, height: float, top: float = 0.45) -> tuple[Figure, np.ndarray]:
    """A grid with fixed margins in inches: a layout engine would draw every figure twice (half the time)."""
    fig, grid = plt.subplots(nrows, ncols, figsize=(width, height), squeeze=False)
    fig.subplots_adjust(left=0.85 / width, right=1 - 0.2 / width, bottom=0.55 / height, top=1 - top / height,
                        wspace=0.32 if ncols > 1 else 0.2, hspace=0.9 / (height / nrows) if nrows > 1 else 0.2)
    return fig, grid


def _finite(x: Array | None) -> Array:
    x = np.asarray([] if x is None else x, dtype=float)
    return x[np.isfinite(x)]


def _log_decimated(f: Array, y: Array) -> tuple[Array, Array]:
    """A line on a log frequency axis (f > 0, increasing) cut to the smallest and largest value of each of
    ``LOG_PIXELS`` log-spaced columns: the same pixels drawn, without a long run's 75 000 points per line."""
    if f.size <= 2 * LOG_PIXELS:
        return f, y
    lf = np.log(f)
    k = minmax_indices(y, ((lf - lf[0]) * (LOG_PIXELS / (lf[-1] - lf[0]))).astype(np.intp))
    return f[k], y[k]


def boxplot(path: Path, title: str, ylabel: str, data: Mapping[str, Mapping[str, Array]]) -> Path:
    """Grouped box plot: one group per axis (or rotor), one box per run side by side (as fig. 3.2 / 6.2)."""
    runs = list(data)
    axes = list(next(iter(data.values())))
    fig, grid = _subplots(1, 1, max(6.0, 1.1 * len(axes) * max(1, len(runs)) ** 0.6), 4.2)
    ax = grid[0, 0]
    width = 0.8 / len(runs)
    for j, run in enumerate(runs):
        pos = [i + (j - (len(runs) - 1) / 2) * width for i in range(len(axes))]
        values = [_finite(data[run].get(a)) for a in axes]
        color = COLORS[j % len(COLORS)]
        bp = ax.boxplot(values, positions=pos, widths=width * 0.85, patch_artist=True, manage_ticks=False,
                        flierprops={"markersize": 1.5, "alpha": 0.3, "markeredgecolor": color},
                        medianprops={"color": "black"})
        for patch in bp["boxes"]:
            patch.set_facecolor(color)
            patch.set_alpha(0.6)
        ax.plot([], [], "s", color=color, label=run)
    ax.set_xticks(range(len(axes)), axes)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    if len(runs) > 1:
        ax.legend(fontsize=8)
    return _save(fig, path)


def spectra(path: Path, title: str, unit: str,
            data: Mapping[str, Mapping[str, tuple[Array, Array, Array]]]) -> Path:
    """Per axis: log–log amplitude spectrum (left) and cumulative RMS (right), one line per run (fig. 3.6)."""
    runs = list(data)
    axes = list(next(iter(data.values())))
    fig, grid = _subplots(len(axes), 2, 10.0, 2.1 * len(axes) + 0.6)
    for i, a in enumerate(axes):
        for j, run in enumerate(runs):
            if a not in data[run]:
                continue
            f, amp, cum = data[run][a]
            color = COLORS[j % len(COLORS)]
            grid[i, 0].loglog(*_log_decimated(f[1:], np.maximum(amp[1:], 1e-300)), color=color, lw=0.7, label=run)
            grid[i, 1].semilogx(*_log_decimated(f[1:], cum[1:]), color=color, lw=1.0, label=run)
        grid[i, 0].set_ylabel(f"{a} [{unit}]")
        grid[i, 1].set_ylabel(f"cum. RMS {a} [{unit}]")
        for ax in grid[i]:
            ax.grid(alpha=0.3)
    grid[0, 0].set_title(f"{title}: amplitude spectrum")
    grid[0, 1].set_title("cumulative RMS")
    for ax in grid[-1]:
        ax.set_xlabel("frequency [Hz]")
    if len(runs) > 1:
        grid[0, 1].legend(fontsize=8)
    return _save(fig, path)


def cross_spectra(path: Path, title: str, data: Mapping[str, Mapping[str, tuple[Array, Array]]]) -> Path:
    """|CSD| per signal pair, one line per run (figs 3.11 / 3.12)."""
    pairs = list(data)
    ncols = min(3, len(pairs))
    nrows = -(-len(pairs) // ncols)
    fig, grid = _subplots(nrows, ncols, 4.2 * ncols, 2.8 * nrows + 0.8, top=0.8)
    for k, pair in enumerate(pairs):
        ax = grid[k // ncols, k % ncols]
        for j, (run, (f, mag)) in enumerate(data[pair].items()):
            ax.semilogy(f[1:], np.maximum(mag[1:], 1e-300), color=COLORS[j % len(COLORS)], lw=0.8, label=run)
        ax.set_title(pair, fontsize=9)
        ax.set_xlabel("frequency [Hz]")
        ax.grid(alpha=0.3)
    for k in range(len(pairs), nrows * ncols):
        grid[k // ncols, k % ncols].axis("off")
    grid[0, 0].set_ylabel("|Pxy|")
    grid[0, 0].legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def solve_histogram(path: Path, data: Mapping[str, Array], deadline_ms: float) -> Path:
    """Solve-time histograms on a shared axis with the deadline marked (fig. 6.1)."""
    fig, grid = _subplots(1, 1, 7.0, 3.8)
    ax = grid[0, 0]
    finite = [np.asarray(x)[np.isfinite(x)] for x in data.values()]
    top = max([deadline_ms, *(float(np.max(x)) for x in finite if x.size)]) * 1.05
    bins = np.linspace(0.0, top, 120)
    for j, (name, x) in enumerate(zip(data, finite)):
        if x.size:
            ax.hist(x, bins=bins, histtype="step", lw=1.2, color=COLORS[j % len(COLORS)], label=name)
    ax.axvline(deadline_ms, color="red", ls="--", lw=1, label=f"deadline {deadline_ms:g} ms")
    ax.set_yscale("log")
    ax.set_xlabel("solve time [ms]")
    ax.set_ylabel("ticks")
    ax.set_title("Solve-time distribution")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)
