"""Success and precision plots (OTB style) as PNG, drawn with matplotlib's Agg backend."""

from __future__ import annotations

from pathlib import Path

from siamevent.evaluation.metrics import PRECISION_AT_PX, PRECISION_THRESHOLDS_PX, SUCCESS_THRESHOLDS, Curves
from siamevent.io_utils import atomic_path


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt, *plt.subplots(figsize=(6, 4.5), dpi=100)


def _save(plt, fig, path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)


def save_success_plot(curves: dict[str, Curves], path: str | Path, title: str = "Success plot") -> None:
    """Success rate against the overlap threshold; legend ranked by success score."""
    plt, fig, ax = _figure()
    for name, c in sorted(curves.items(), key=lambda item: -item[1].success_score):
        ax.plot(SUCCESS_THRESHOLDS, c.success, label=f"{name} [{c.success_score:.3f}]")
    ax.set(xlabel="Overlap threshold", ylabel="Success rate", title=title, xlim=(0, 1), ylim=(0, 1.05))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    _save(plt, fig, path)


def save_precision_plot(curves: dict[str, Curves], path: str | Path, title: str = "Precision plot") -> None:
    """Precision against the centre-error threshold (px); legend ranked by precision@20."""
    plt, fig, ax = _figure()
    for name, c in sorted(curves.items(), key=lambda item: -item[1].precision_at_20):
        ax.plot(PRECISION_THRESHOLDS_PX, c.precision, label=f"{name} [{c.precision_at_20:.3f}]")
    ax.axvline(PRECISION_AT_PX, color="grey", lw=0.5)
    ax.set(xlabel="Location error threshold (px)", ylabel="Precision", title=title,
           xlim=(0, PRECISION_THRESHOLDS_PX[-1]), ylim=(0, 1.05))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    _save(plt, fig, path)
