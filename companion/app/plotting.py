"""Pictures for a person: matplotlib on the Agg backend (no screen), and the
airport drawn once for every plot of the project."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402,F401  (re-exported for the plotting modules)

from ..airspace.airport import Airport  # noqa: E402


def picture_path(out: Path, default_name: str) -> Path:
    """Where a picture asked for as `out` is written: inside `out` under
    default_name when it is a folder, with .png added when it names no
    format (matplotlib would add it silently, and the path printed would be wrong)."""
    out = Path(out)
    if out.is_dir():
        return out / default_name
    return out if out.suffix else out.with_name(out.name + ".png")


def finish_map(fig, ax, lim_km: float, title: str, path) -> None:
    """A square map of the local frame (km) around the airport, labelled,
    with its legend, saved as PNG and closed."""
    ax.set_aspect("equal")
    ax.set_xlim(-lim_km, lim_km)
    ax.set_ylim(-lim_km, lim_km)
    ax.grid(alpha=0.3)
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def draw_runways(ax, airport: Airport) -> None:
    """The runways in km of the local frame, each end labelled."""
    for r in airport.runways:
        far = r.threshold + r.along * r.length
        ax.plot([r.threshold[0] / 1000, far[0] / 1000], [r.threshold[1] / 1000, far[1] / 1000],
                color="k", lw=4, solid_capstyle="butt")
        ax.annotate(r.ident, r.threshold / 1000 - r.along * 0.35, ha="center", va="center", fontsize=8)
