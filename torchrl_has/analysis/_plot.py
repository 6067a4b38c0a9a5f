"""Figure helpers shared by the analysis modules."""

from __future__ import annotations

from pathlib import Path


def save_figure(fig, plt, path: str | Path, dpi: int = 120) -> Path:
    """Saves ``fig`` as ``path`` (parents created) and closes it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
