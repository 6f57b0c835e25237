"""Drawing any registered system from its declared scene (``System.scene``): bodies, masses,
links, the desired output, input arrows and a status line, in the x–z plane.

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
    """Draws frames of ``system``; the view follows the scene's ``center`` horizontally so long
    moves stay in view."""

    def __init__(self, render_mode: str, fps: int, system: Any = None) -> None:
        if system is not None and system.scene is None:
            raise NotImplementedError(f"the {system.name} system declares no scene to draw")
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
            pygame.display.set_caption(f"{system.stem if system is not None else ''}NatCoord")
        else:
            self.window = None
        self.surface = pygame.Surface((WIDTH, HEIGHT))
        self.clock = pygame.time.Clock()
        self.font = pygame.font.Font(None, 20)
        self.system = system

    def __getstate__(self) -> dict[str, Any]:
        # pygame's module, surfaces, font and clock do not pickle: a copy draws on new ones.
        return {"mode": self.mode, "fps": self.fps, "system": self.system}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["mode"], state["fps"], state.get("system"))

    def draw(self, q: np.ndarray, desired: np.ndarray, applied: np.ndarray, t: float):
        """One frame of the state ``q`` (n,) with the desired outputs ``desired`` (l,) and the
        applied inputs ``applied`` (l,) at time ``t`` [s]."""
        scene = self.system.scene(np.asarray(q), np.asarray(desired), np.asarray(applied))
        pg = self.pygame
        surf = self.surface
        surf.fill((255, 255, 255))
        cx = scene.center  # view centre [m]
        top = 60

        def px(x: float, z: float) -> tuple[int, int]:
            return int(WIDTH / 2 + (x - cx) * SCALE), int(top - z * SCALE)

        if scene.rail is not None:
            _, rail_y = px(0.0, scene.rail)
            pg.draw.line(surf, (120, 120, 120), (0, rail_y), (WIDTH, rail_y), 2)
            for k in range(-5, 6):  # metre ticks on the rail
                x, _ = px(np.floor(cx) + k, 0.0)
                pg.draw.line(surf, (180, 180, 180), (x, rail_y - 4), (x, rail_y + 4), 1)
        for x, z in scene.targets:  # desired output: dashed line and a ring
            dx, dy = px(x, z)
            for y in range(top + 10, HEIGHT - 20, 12):
                pg.draw.line(surf, (0, 160, 0), (dx, y), (dx, y + 6), 2)
            pg.draw.circle(surf, (0, 160, 0), (dx, dy), 14, 2)
        for a, b in scene.links:
            pg.draw.line(surf, (60, 60, 60), px(*a), px(*b), 2)
        for x, z, w, h in scene.bodies:
            rect = pg.Rect(0, 0, max(2, int(w * SCALE)), max(2, int(h * SCALE)))
            rect.center = px(x, z)
            pg.draw.rect(surf, (40, 70, 160), rect, border_radius=4)
        for x, z in scene.masses:
            pg.draw.circle(surf, (200, 60, 40), px(x, z), 11)
        for x, z, value in scene.arrows:  # ARROW_PX per unit of input, at most 2.5
            ax, ay = px(x, z)
            length = int(np.clip(value, -2.5, 2.5) * ARROW_PX)
            if length != 0:
                tip = (ax + length, ay)
                pg.draw.line(surf, (230, 140, 0), (ax, ay), tip, 4)
                sgn = 1 if length > 0 else -1
                pg.draw.polygon(
                    surf,
                    (230, 140, 0),
                    [tip, (tip[0] - 10 * sgn, tip[1] - 6), (tip[0] - 10 * sgn, tip[1] + 6)],
                )
        inputs = "  ".join(f"{v:+.3f}" for v in np.asarray(applied).reshape(-1))
        text = f"t = {t:5.2f} s   u = {inputs}   {scene.label}"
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
