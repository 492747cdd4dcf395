"""A top-down picture of a planar swarm drawn with numpy: the point-mass backend's ``render`` (no GL)."""

from __future__ import annotations

import numpy as np

COLOURS = {
    "background": (250, 250, 250), "grid": (225, 225, 225), "herded": (40, 90, 200),
    "herding": (235, 130, 20), "lost": (160, 160, 160), "target": (200, 30, 30),
}


def top_down_image(
    positions: np.ndarray, alive: np.ndarray, herding: np.ndarray | None, target: np.ndarray | None,
    width: int, height: int, body_radius: float = 0.75, min_extent: float = 30.0,
) -> np.ndarray:
    """A top-down picture of a planar swarm, drawn with numpy (no GL, no loop over drones).

    The view follows the live drones (their bounding box plus a margin, at least ``min_extent`` m wide);
    grid lines every 10 m; herding drones orange, herded blue, lost grey, the target a red cross.

    Args:
        positions: ``(n, 2)`` horizontal positions, m.
        alive: ``(n,)`` bool.
        herding: optional ``(n,)`` bool role flags ς.
        target: optional ``(2,)`` target centre, m.
        width, height: image size in pixels.
        body_radius: drawn drone radius, m (at least 2 pixels).
        min_extent: smallest shown width of the world, m.

    Returns:
        ``(height, width, 3)`` uint8 RGB.
    """
    image = np.empty((height, width, 3), dtype=np.uint8)
    image[:] = COLOURS["background"]
    shown = positions[alive] if alive.any() else positions
    shown = shown[np.isfinite(shown).all(axis=1)]
    if shown.size == 0:
        return image
    low, high = shown.min(axis=0), shown.max(axis=0)
    centre = 0.5 * (low + high)
    extent = max(min_extent, 1.2 * float(np.max(high - low)) + 4.0 * body_radius)
    px_per_m = min(width, height) / extent

    def to_pixel(xy: np.ndarray) -> np.ndarray:  # (k, 2) m -> (k, 2) int (column, row), y up
        col = (xy[:, 0] - centre[0]) * px_per_m + 0.5 * width
        row = 0.5 * height - (xy[:, 1] - centre[1]) * px_per_m
        return np.stack([col, row], axis=1).round().astype(np.int64)

    xs = centre[0] + (np.arange(width) + 0.5 - 0.5 * width) / px_per_m  # world x of each pixel column
    ys = centre[1] - (np.arange(height) + 0.5 - 0.5 * height) / px_per_m  # world y of each pixel row
    image[:, np.flatnonzero(np.diff(np.floor(xs / 10.0)))] = COLOURS["grid"]
    image[np.flatnonzero(np.diff(np.floor(ys / 10.0)))] = COLOURS["grid"]
    colour = np.tile(np.array(COLOURS["herded"], dtype=np.uint8), (positions.shape[0], 1))
    if herding is not None:
        colour[herding] = COLOURS["herding"]
    colour[~alive] = COLOURS["lost"]
    radius = max(2, round(body_radius * px_per_m))
    dy, dx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    disc = np.stack([dx[dx**2 + dy**2 <= radius**2], dy[dx**2 + dy**2 <= radius**2]], axis=1)  # (k, 2)
    finite = np.isfinite(positions).all(axis=1)
    pixels = to_pixel(positions[finite])[:, None, :] + disc[None]  # (n, k, 2)
    col, row = pixels[..., 0], pixels[..., 1]
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    drone = np.broadcast_to(np.arange(int(finite.sum()))[:, None], inside.shape)
    image[row[inside], col[inside]] = colour[finite][drone[inside]]
    if target is not None and np.isfinite(target).all():
        c, r = to_pixel(np.asarray(target, dtype=float)[None])[0]
        arm = np.arange(-2 * radius, 2 * radius + 1)
        for rr, cc in ((r + arm, c + arm), (r - arm, c + arm)):  # the two strokes of the cross
            keep = (rr >= 0) & (rr < height) & (cc >= 0) & (cc < width)
            image[rr[keep], cc[keep]] = COLOURS["target"]
    return image
