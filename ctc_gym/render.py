"""Drawing a cart with a hanging payload (cart-pole, crane): cart, rope, payload, the desired
payload position and a force arrow.

pygame is imported lazily (``pip install "ctc-gym[render]"``); without it rendering raises
``gymnasium.error.DependencyNotInstalled``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.error import DependencyNotInstalled

WIDTH, HEIGHT = 600, 400
SCALE = 180.0  # [pixels per metre]
ARROW_PX = 80.0  # [pixels per newton] of the force arrow


class Renderer:
    """Draws frames; the view follows the cart horizontally so long moves stay in view."""

    def __init__(self, render_mode: str, fps: int) -> None:
        try:
            import pygame
        except ImportError as exc:
            raise DependencyNotInstalled(
                'pygame is not installed; run `pip install "ctc-gym[render]"` (or `pip install pygame`)'
            ) from exc
        self.pygame = pygame
        self.mode = render_mode
        self.fps = fps
        pygame.font.init()
        if render_mode == "human":
            pygame.display.init()
            self.window = pygame.display.set_mode((WIDTH, HEIGHT))
            pygame.display.set_caption("CartPoleNatCoord")
        else:
            self.window = None
        self.surface = pygame.Surface((WIDTH, HEIGHT))
        self.clock = pygame.time.Clock()
        self.font = pygame.font.Font(None, 20)

    def __getstate__(self) -> dict[str, Any]:
        # pygame's module, surfaces, font and clock do not pickle: a copy draws on new ones.
        return {"mode": self.mode, "fps": self.fps}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["mode"], state["fps"])

    def draw(self, points: dict, force: float, t: float):
        """One frame. ``points`` from the model's ``render_points``: cart, payload and desired
        payload (x, z) [m] and a label; ``force`` is the cart force [N]."""
        pg = self.pygame
        surf = self.surface
        surf.fill((255, 255, 255))
        x1, _ = points["cart"]
        x2, z2 = points["payload"]
        xd, zd = points["desired"]
        cx = 0.5 * (x1 + xd)  # view centre [m]
        rail_y = 60

        def px(x: float, z: float) -> tuple[int, int]:
            return int(WIDTH / 2 + (x - cx) * SCALE), int(rail_y - z * SCALE)

        pg.draw.line(surf, (120, 120, 120), (0, rail_y), (WIDTH, rail_y), 2)
        for k in range(-5, 6):  # metre ticks on the rail
            x, _ = px(np.floor(cx) + k, 0.0)
            pg.draw.line(surf, (180, 180, 180), (x, rail_y - 4), (x, rail_y + 4), 1)
        cart = pg.Rect(0, 0, 60, 26)
        cart.center = px(x1, 0.0)
        pg.draw.rect(surf, (40, 70, 160), cart, border_radius=4)
        dx, _ = px(xd, 0.0)  # desired payload position: dashed line and a ring
        for y in range(rail_y + 10, HEIGHT - 20, 12):
            pg.draw.line(surf, (0, 160, 0), (dx, y), (dx, y + 6), 2)
        pg.draw.circle(surf, (0, 160, 0), px(xd, zd), 14, 2)
        pg.draw.line(surf, (60, 60, 60), px(x1, 0.0), px(x2, z2), 2)
        pg.draw.circle(surf, (200, 60, 40), px(x2, z2), 11)
        ax, ay = px(x1, 0.0)  # force arrow above the cart: ARROW_PX per newton, at most 2.5 N
        length = int(np.clip(force, -2.5, 2.5) * ARROW_PX)
        if length != 0:
            tip = (ax + length, ay - 25)
            pg.draw.line(surf, (230, 140, 0), (ax, ay - 25), tip, 4)
            sgn = 1 if length > 0 else -1
            pg.draw.polygon(
                surf, (230, 140, 0), [tip, (tip[0] - 10 * sgn, tip[1] - 6), (tip[0] - 10 * sgn, tip[1] + 6)]
            )
        text = (
            f"t = {t:5.2f} s   F = {force:+.3f} N   x2 - x2d = {1e3 * (x2 - xd):+.1f} mm"
            f"{points.get('label', '')}"
        )
        surf.blit(self.font.render(text, True, (0, 0, 0)), (10, HEIGHT - 22))
        if self.mode == "human":
            self.window.blit(surf, (0, 0))
            pg.event.pump()
            pg.display.flip()
            self.clock.tick(self.fps)
            return None
        return np.transpose(np.array(pg.surfarray.pixels3d(surf)), axes=(1, 0, 2)).copy()

    def close(self) -> None:
        if self.window is not None:
            self.pygame.display.quit()
            self.window = None
