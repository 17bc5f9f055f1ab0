"""A tiny headless 2-D canvas (Pillow) for the analytic envs' ``rgb_array`` frames."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw


class Canvas:
    """Draws in world coordinates onto a square RGB image.

    :param extent: half-width of the square world window, in metres, centred on ``center``.
    :param size: image side in pixels.
    :param center: world point at the image centre.
    """

    def __init__(self, extent: float, size: int = 400, center: tuple[float, float] = (0.0, 0.0)) -> None:
        self.size = size
        self.scale = size / (2.0 * extent)
        self.center = center
        self.image = Image.new("RGB", (size, size), (245, 245, 240))
        self.draw = ImageDraw.Draw(self.image)

    def px(self, x: float, y: float) -> tuple[float, float]:
        """World (x, y), y up, to pixel coordinates."""
        return (
            self.size / 2 + (x - self.center[0]) * self.scale,
            self.size / 2 - (y - self.center[1]) * self.scale,
        )

    def line(self, p, q, color=(40, 40, 40), width: float = 0.02) -> None:
        self.draw.line([self.px(*p), self.px(*q)], fill=color, width=max(1, int(width * self.scale)))

    def circle(self, p, radius: float, color=(200, 60, 40), outline=None) -> None:
        cx, cy = self.px(*p)
        r = max(1.0, radius * self.scale)
        self.draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=color, outline=outline)

    def cross(self, p, radius: float, color=(40, 160, 60), width: float = 0.015) -> None:
        x, y = p
        self.line((x - radius, y - radius), (x + radius, y + radius), color, width)
        self.line((x - radius, y + radius), (x + radius, y - radius), color, width)

    def rectangle(self, p, q, color=(90, 90, 200)) -> None:
        (x0, y0), (x1, y1) = self.px(*p), self.px(*q)
        self.draw.rectangle([min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)], fill=color)

    def to_array(self) -> np.ndarray:
        return np.asarray(self.image, dtype=np.uint8).copy()
