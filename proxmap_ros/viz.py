"""Pictures of grids in the paper's colours: occupied red, unknown green, free blue.

Arrays follow the grid convention (rows = +y left, columns = +x forward); pictures for people
are turned so that the robot looks up the page and its left is on the left.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .core import grid as g

# RGB per class, index = class id (FREE, UNKNOWN, OCCUPIED)
CLASS_COLOURS = np.array([[0, 0, 255], [0, 160, 0], [255, 0, 0]], dtype=np.uint8)


def to_picture(array: np.ndarray) -> np.ndarray:
    """Grid-convention array -> image orientation (forward up, left on the left)."""
    # row index i grows to the left (+y), column j grows forward (+x). Up the page is +x, so the
    # picture's row is the reversed j; left to right on the page is -y, so its column is reversed
    # i.
    return np.ascontiguousarray(np.swapaxes(np.asarray(array)[::-1, ::-1], 0, 1))


def classes_rgb(classes: np.ndarray) -> np.ndarray:
    """Class indices (H, W) -> RGB picture (H, W, 3) uint8, forward up."""
    return to_picture(CLASS_COLOURS[np.asarray(classes, dtype=np.int64)])


def counts_rgb(counts: np.ndarray) -> np.ndarray:
    return classes_rgb(g.counts_to_class(counts))


def wire_rgb(wire: np.ndarray) -> np.ndarray:
    """OccupancyGrid.data (H, W) -> RGB, classifying 0..100 values by the paper's thresholds."""
    prob = g.decode_prob(wire)
    return classes_rgb(g.prob_to_class(prob))


def confidence_rgb(wire: np.ndarray) -> np.ndarray:
    """A 0..100 confidence grid -> grey picture (white = 100), unknown (-1) shown green."""
    wire = np.asarray(wire)
    v = np.clip(wire, 0, 100).astype(np.float32) * 2.55
    rgb = np.repeat(v[..., None], 3, axis=-1).astype(np.uint8)
    rgb[wire < 0] = CLASS_COLOURS[g.UNKNOWN]
    return to_picture(rgb)


def save_sheet(
    rows, path, titles=None, row_labels=None, footer: str | None = None, dpi: int = 80
) -> Path:
    """Write a PNG sheet of RGB pictures. ``rows`` is a list of lists of (H, W, 3) arrays."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nrows, ncols = len(rows), max(len(r) for r in rows)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(2.4 * ncols, 2.4 * nrows + (0.4 if footer else 0)), squeeze=False
    )
    for r, row in enumerate(rows):
        for c in range(ncols):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            if c < len(row) and row[c] is not None:
                ax.imshow(row[c], interpolation="nearest")
            else:
                ax.axis("off")
            if titles is not None and r == 0 and c < len(titles):
                ax.set_title(titles[c], fontsize=9)
            if row_labels is not None and c == 0:
                ax.set_ylabel(row_labels[r], fontsize=8)
    if footer:
        fig.text(0.5, 0.005, footer, ha="center", va="bottom", fontsize=7)
    fig.tight_layout(rect=(0, 0.03 if footer else 0, 1, 1))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
