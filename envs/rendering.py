"""A tiny numpy raster canvas for ``render_mode="rgb_array"``, so the envs need no graphics library."""

from __future__ import annotations

import numpy as np

Color = tuple[int, int, int]


def check_render_mode(render_mode: str | None, allowed: list[str]) -> None:
    """Raise a ValueError unless ``render_mode`` is None or one of the env's ``allowed`` modes."""
    if render_mode not in (None, *allowed):
        raise ValueError(f"render_mode must be None or one of {allowed}, got {render_mode!r}.")


class Canvas:
    """An RGB image addressed in world coordinates (y pointing up).

    :param width: image width in pixels.
    :param height: image height in pixels.
    :param x_range: world x interval shown from the left to the right edge.
    :param y_range: world y interval shown from the bottom to the top edge.
    :param background: background colour.
    """

    def __init__(
        self,
        width: int,
        height: int,
        x_range: tuple[float, float],
        y_range: tuple[float, float],
        background: Color = (255, 255, 255),
    ):
        self.image = np.empty((height, width, 3), dtype=np.uint8)
        self.image[:] = background
        self.x_range = x_range
        self.y_range = y_range
        # Pixel-centre world coordinates, computed once for the vectorised shape masks.
        xs = x_range[0] + (np.arange(width) + 0.5) / width * (x_range[1] - x_range[0])
        ys = y_range[1] - (np.arange(height) + 0.5) / height * (y_range[1] - y_range[0])
        self._x, self._y = np.meshgrid(xs, ys)

    def disc(self, centre, radius: float, color: Color) -> None:
        """Fill a disc of ``radius`` world units around ``centre``."""
        mask = (self._x - centre[0]) ** 2 + (self._y - centre[1]) ** 2 <= radius**2
        self.image[mask] = color

    def ring(self, centre, radius: float, width: float, color: Color) -> None:
        """Draw a circle of ``radius`` with a line ``width`` in world units."""
        distance = np.hypot(self._x - centre[0], self._y - centre[1])
        self.image[np.abs(distance - radius) <= width / 2] = color

    def rectangle(self, lower, upper, color: Color, fill: bool = True, width: float = 0.0) -> None:
        """Fill (or outline with ``width``) the axis-aligned rectangle from ``lower`` to ``upper``."""
        inside = (self._x >= lower[0]) & (self._x <= upper[0]) & (self._y >= lower[1]) & (self._y <= upper[1])
        if not fill:
            inner = (
                (self._x >= lower[0] + width)
                & (self._x <= upper[0] - width)
                & (self._y >= lower[1] + width)
                & (self._y <= upper[1] - width)
            )
            inside &= ~inner
        self.image[inside] = color

    def segment(self, start, end, width: float, color: Color) -> None:
        """Draw the line segment from ``start`` to ``end`` with a line ``width`` in world units."""
        start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
        direction = end - start
        length_sq = float(direction @ direction) or 1e-12
        t = np.clip(((self._x - start[0]) * direction[0] + (self._y - start[1]) * direction[1]) / length_sq, 0, 1)
        distance = np.hypot(self._x - (start[0] + t * direction[0]), self._y - (start[1] + t * direction[1]))
        self.image[distance <= width / 2] = color
