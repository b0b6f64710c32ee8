"""Error histograms like the paper's Figs. 4 and 6 (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from poe_calibration.io.atomic import atomic_file


def error_histograms(panels: dict[str, dict[str, NDArray[np.float64]]], path: str | Path,
                     unit: str, title: str) -> None:
    """One panel per study (e.g. nominal / strict / relax); in each, a histogram of the
    per-trial max verification error per method, on shared bins."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 3.8), squeeze=False)
    for ax, (name, series) in zip(axes[0], panels.items(), strict=True):
        values = np.concatenate([v[np.isfinite(v)] for v in series.values()])
        # shared bins up to the 98th percentile: a few runaway trials must not squash
        # the histograms; they are counted in the legend instead
        top = float(np.percentile(values, 98)) if values.size else 1.0
        bins = np.linspace(values.min(), top, 40) if values.size else 10
        for label, v in series.items():
            v = v[np.isfinite(v)]
            beyond = int(np.sum(v > top))
            text = f"{label} ({beyond} beyond {top:.3g})" if beyond else label
            ax.hist(v[v <= top], bins=bins, alpha=0.55, label=text)
        ax.set_title(name)
        ax.set_xlabel(f"max error over verification poses ({unit})")
        ax.set_ylabel("trials")
        ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_file(path, "wb") as image:
        fig.savefig(image, dpi=110, format=Path(path).suffix.lstrip(".") or "png")
    plt.close(fig)
