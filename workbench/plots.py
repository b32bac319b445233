"""Figures as PNG files (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["figure", "save_figure", "save_matrix_png"]


def figure(*args, **kwargs):
    """A matplotlib figure on the Agg canvas (never a GUI backend)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt.figure(*args, **kwargs)


def save_figure(fig, path: str | Path) -> Path:
    """Write a figure to ``path`` (folders made) and release it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def save_matrix_png(path: str | Path, M: np.ndarray, title: str, xlabel: str, ylabel: str,
                    colorbar: str = "", marks: list[tuple[str, list[int]]] | None = None,
                    cmap: str = "viridis") -> Path:
    """Write a matrix as an annotated heat map.

    Parameters
    ----------
    M : ndarray, shape (n, m)
    marks : list of (label, lags), optional
        Diagonals to outline, e.g. ``[("period 38", [38, -38])]``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = figure(figsize=(6.4, 5.6), dpi=110)
    ax = fig.add_subplot(111)
    im = ax.imshow(M, cmap=cmap, origin="upper", interpolation="nearest")
    cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    cb.set_label(colorbar)
    n, m = M.shape
    for label, lags in marks or []:
        for i, k in enumerate(lags):
            x = np.arange(max(0, k), min(m, n + k))
            ax.plot(x, x - k, "w--", lw=0.9, alpha=0.8, label=label if i == 0 else None)
    if marks:
        ax.legend(loc="lower left", fontsize=8, framealpha=0.6)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    fig.tight_layout()
    return save_figure(fig, path)
