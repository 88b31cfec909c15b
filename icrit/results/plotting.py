"""The off-screen matplotlib the report's figures draw with (the Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (unless a backend was chosen already)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def save(fig, path: Path) -> None:
    """Lay ``fig`` out, write it to ``path`` and close it."""
    plt = pyplot()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
