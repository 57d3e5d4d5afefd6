"""The figure helper every report shares: a matplotlib figure saved as PNG atomically."""

from __future__ import annotations

from pathlib import Path

from ..io import atomic_path


def savefig_atomic(fig, path: Path | str, dpi: int = 120) -> Path:
    """Save a matplotlib figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    try:
        return atomic_path(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png", bbox_inches="tight"))
    finally:
        plt.close(fig)
