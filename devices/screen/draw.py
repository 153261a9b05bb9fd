"""Drawing the participant's screen with pygame: the first-person view, the visual cue, the pad.

Layout (px): the first-person view (640 x 480, the C170's picture) on the left; with a mouse, a
pad of the master device's horizontal workspace on the right, where the pointer's position, while
the left button is held, is (xh, yh). In V conditions the visual cue of seed Figure 9 is drawn
over the bottom-right corner of the view: the master device's workspace, the feasible line
span[e_f] in red and the command point (xh, yh) as a white disc. xh points to the participant's
left and yh away from them (seed Figure 6), so on the screen +xh is leftwards and +yh upwards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pygame

from devices.screen.scene import FLOOR, ROOM, Camera, Scene, polygons

CUE_LINE = (230, 25, 25)
CUE_POINT = (255, 255, 255)
CUE_BACK = (18, 18, 22)
PAD_BACK = (28, 30, 36)
PAD_EDGE = (120, 125, 135)
TEXT = (230, 230, 230)


@dataclass(frozen=True)
class Layout:
    """Where each part of the screen is (px)."""

    view: pygame.Rect
    cue: pygame.Rect  #: the visual cue's square, inside the view
    pad: pygame.Rect | None  #: the mouse pad, beside the view
    size: tuple[int, int]


def layout(camera: Camera, with_pad: bool) -> Layout:
    """The screen's layout for a camera picture and, with a mouse, a pad beside it."""
    w, h = camera.width, camera.height
    view = pygame.Rect(0, 0, w, h)
    side = h * 3 // 8
    cue = pygame.Rect(w - side - 10, h - side - 10, side, side)
    pad = pygame.Rect(w, 0, h * 2 // 3, h) if with_pad else None
    return Layout(view, cue, pad, (w + (pad.width if pad else 0), h))


def device_to_px(rect: pygame.Rect, radius_m: float, xh: float, yh: float) -> tuple[float, float]:
    """A point of the master device's plane (m) in a square drawing of its workspace (px):
    the workspace circle fills the square less a margin; +xh is leftwards, +yh upwards."""
    scale = 0.45 * rect.width / radius_m
    return (rect.centerx - scale * xh, rect.centery - scale * yh)


def px_to_device(rect: pygame.Rect, radius_m: float, px: float, py: float) -> tuple[float, float]:
    """Inverse of :func:`device_to_px`, clipped to the workspace circle (m)."""
    scale = 0.45 * rect.width / radius_m
    xh, yh = (rect.centerx - px) / scale, (rect.centery - py) / scale
    r = math.hypot(xh, yh)
    if r > radius_m:
        xh, yh = xh * radius_m / r, yh * radius_m / r
    return xh, yh


def draw_view(
    surface: pygame.Surface,
    rect: pygame.Rect,
    scene: Scene,
    camera: Camera,
    pose2: tuple[float, float, float],
    pose1: tuple[float, float, float],
) -> None:
    """The first-person view from the camera robot at ``pose2`` (robot 1 at ``pose1``)."""
    view = surface.subsurface(rect)
    horizon = round(camera.horizon())
    view.fill(ROOM, pygame.Rect(0, 0, rect.width, max(0, horizon)))
    view.fill(FLOOR, pygame.Rect(0, max(0, horizon), rect.width, rect.height))
    floor, upright = polygons(scene, camera, pose2, pose1)
    for layer in (floor, upright):
        for pts, color in layer:
            pygame.draw.polygon(view, color, pts)


def draw_cue(
    surface: pygame.Surface,
    rect: pygame.Rect,
    radius_m: float,
    ef: tuple[float, float],
    point: tuple[float, float],
) -> None:
    """The visual cue (seed Figures 6, 9): the workspace, the feasible line along ``ef`` through
    the centre, and the command point ``point`` = (xh, yh), in the square ``rect``."""
    pygame.draw.rect(surface, CUE_BACK, rect)
    c = rect.center
    r_px = 0.45 * rect.width
    pygame.draw.circle(surface, PAD_EDGE, c, round(r_px), 1)
    dx, dy = -ef[0] * r_px, -ef[1] * r_px  # +xh leftwards, +yh upwards
    pygame.draw.line(surface, CUE_LINE, (c[0] - dx, c[1] - dy), (c[0] + dx, c[1] + dy), 3)
    px, py = device_to_px(rect, radius_m, *point)
    # pygame centres a disc on the corner of pixel (i, j), i.e. at (i, j): rounding puts it
    # within 0.71 px of the point
    pygame.draw.circle(surface, CUE_POINT, (round(px), round(py)), 6)


def draw_pad(surface: pygame.Surface, rect: pygame.Rect, radius_m: float, engaged: bool) -> None:
    """The mouse pad: the workspace's outline and centre; nothing of the command (that is the
    visual cue's, shown only in V conditions)."""
    pygame.draw.rect(surface, PAD_BACK, rect)
    side = pygame.Rect(0, 0, rect.width, rect.width)
    side.center = rect.center
    r_px = 0.45 * side.width
    pygame.draw.circle(surface, PAD_EDGE if not engaged else TEXT, side.center, round(r_px), 2)
    cx, cy = side.center
    pygame.draw.line(surface, PAD_EDGE, (cx - 8, cy), (cx + 8, cy), 1)
    pygame.draw.line(surface, PAD_EDGE, (cx, cy - 8), (cx, cy + 8), 1)


def pad_square(rect: pygame.Rect) -> pygame.Rect:
    """The square of the pad in which the workspace is drawn (the pointer's reference)."""
    side = pygame.Rect(0, 0, rect.width, rect.width)
    side.center = rect.center
    return side


def draw_message(surface: pygame.Surface, rect: pygame.Rect, lines: list[str]) -> None:
    """Text centred over ``rect`` (between trials: what comes next)."""
    font = pygame.font.Font(None, 30)
    y = rect.centery - 18 * len(lines)
    for line in lines:
        img = font.render(line, True, TEXT)
        surface.blit(img, img.get_rect(center=(rect.centerx, y)))
        y += 36
