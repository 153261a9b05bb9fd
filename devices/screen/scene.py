"""What the first-person view shows, as plain geometry, and the camera that projects it.

The simulated camera renders no pixels (``devices.sim.camera``): the participant's screen draws
the view from a :class:`Scene` (corridor walls, obstacles, the task's lines, in world
coordinates) and the camera's pose. The projection is a pinhole camera with the Logitech C170's
picture (640 x 480, 4:3, square pixels) and horizontal field of view, mounted on the camera robot
at ``height`` and pitched down so that the fore-running robot, which the FPV-centring control
keeps on the optical axis L ahead, sits at the centre of the picture (seed Figure 9).

Everything here is pure Python and deterministic, so the tests check the picture's geometry
without a window; :mod:`devices.screen.draw` turns the polygons into pixels.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

Point3 = tuple[float, float, float]
Color = tuple[int, int, int]

WALL = (205, 200, 190)
WALL_TOP = (150, 145, 140)
OBSTACLE = (140, 100, 70)
OBSTACLE_TOP = (175, 130, 95)
FLOOR = (92, 96, 104)
ROOM = (38, 40, 46)
LINE2 = (220, 30, 30)  # the red line at point 2 (seed Figure 8)
FINISH = (30, 190, 60)
ROBOT = (40, 90, 215)  # the fore-running robot
ROBOT_TOP = (70, 120, 235)
SPONGE = (235, 205, 60)
SPONGE_TOP = (250, 225, 100)


@dataclass(frozen=True)
class Scene:
    """The world the camera films, in metres and world coordinates (z up)."""

    left_wall: tuple[tuple[float, float], ...]  #: polyline
    right_wall: tuple[tuple[float, float], ...]
    obstacles: tuple[tuple[tuple[float, float], ...], ...]  #: convex polygons
    lines: tuple[tuple[tuple[float, float], tuple[float, float], Color], ...]  #: floor lines
    wall_height: float = 0.30  #: m (chosen: the seed's corridor walls are low boards)
    obstacle_height: float = 0.25  #: m (chosen)
    robot_radius: float = 0.13  #: m, the fore-running robot's footprint
    robot_height: float = 0.12  #: m (chosen)
    sponge_half_length: float = 0.15  #: m, along the robots' axis
    sponge_half_width: float = 0.10  #: m
    sponge_height: float = 0.08  #: m (chosen); the sponge sits midway between the robots


@dataclass(frozen=True)
class Camera:
    """A pinhole camera on the camera robot: picture size (px), horizontal field of view (rad),
    height above the floor and downward pitch (rad)."""

    width: int = 640
    height: int = 480
    hfov: float = 2.0 * math.atan(math.tan(math.radians(29.0)) * 0.8)  # C170, 47.8 degrees
    mount_height: float = 0.20  #: m (chosen)
    pitch: float = math.atan2(0.20 - 0.06, 0.575)  #: aims at robot 1's mid-height L ahead
    near: float = 0.02  #: m, near clipping plane
    far: float = 6.0  #: m, nothing beyond is drawn

    @property
    def focal(self) -> float:
        """Focal length in pixels (square pixels)."""
        return 0.5 * self.width / math.tan(0.5 * self.hfov)

    def to_camera(self, pose: tuple[float, float, float], p: Point3) -> Point3:
        """World point ``p`` in camera coordinates (right, down, depth along the axis), m."""
        cx, cy, heading = pose
        dx, dy = p[0] - cx, p[1] - cy
        c, s = math.cos(heading), math.sin(heading)
        fwd = dx * c + dy * s
        left = -dx * s + dy * c
        up = p[2] - self.mount_height
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        depth = fwd * cp - up * sp
        up_c = fwd * sp + up * cp
        return (-left, -up_c, depth)

    def to_pixel(self, pc: Point3) -> tuple[float, float]:
        """A camera-frame point (depth > 0) on the picture, px from the top-left corner."""
        f = self.focal
        return (0.5 * self.width + f * pc[0] / pc[2], 0.5 * self.height + f * pc[1] / pc[2])

    def horizon(self) -> float:
        """Row of the horizon (points at infinity on the floor's level), px."""
        return 0.5 * self.height - self.focal * math.tan(self.pitch)


def _clip_near(poly: list[Point3], near: float) -> list[Point3]:
    """Sutherland-Hodgman clipping of a camera-frame polygon to depth >= near."""
    out: list[Point3] = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append((a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), near))
    return out


def _box(cx: float, cy: float, heading: float, hl: float, hw: float) -> list[tuple[float, float]]:
    c, s = math.cos(heading), math.sin(heading)
    return [
        (cx + c * dx - s * dy, cy + s * dx + c * dy)
        for dx, dy in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))
    ]


def _prism(
    base: list[tuple[float, float]], height: float, side: Color, top: Color
) -> list[tuple[list[Point3], Color]]:
    faces: list[tuple[list[Point3], Color]] = []
    n = len(base)
    for i in range(n):
        (x0, y0), (x1, y1) = base[i], base[(i + 1) % n]
        faces.append(([(x0, y0, 0.0), (x1, y1, 0.0), (x1, y1, height), (x0, y0, height)], side))
    faces.append(([(x, y, height) for x, y in base], top))
    return faces


def _shade(color: Color, normal_angle: float, heading: float) -> Color:
    """Walls facing the camera are lit, walls seen edge-on darker (a little depth cue)."""
    k = 0.7 + 0.3 * abs(math.cos(normal_angle - heading))
    return (int(color[0] * k), int(color[1] * k), int(color[2] * k))


Polygon = tuple[list[tuple[float, float]], Color]  #: pixel vertices and colour


def polygons(
    scene: Scene,
    camera: Camera,
    pose2: tuple[float, float, float],
    pose1: tuple[float, float, float],
) -> tuple[list[Polygon], list[Polygon]]:
    """The picture as pixel polygons seen from the camera robot at ``pose2`` (x, y, heading)
    with the fore-running robot at ``pose1``: (floor layer, upright layer), each far to near
    (the painter's order: draw the floor layer, then the upright one over it)."""
    cx, cy, heading = pose2
    far2 = camera.far**2

    def visible(x: float, y: float) -> bool:
        return (x - cx) ** 2 + (y - cy) ** 2 < far2

    floor: list[tuple[list[Point3], Color]] = []
    upright: list[tuple[list[Point3], Color]] = []
    for wall in (scene.left_wall, scene.right_wall):
        for (x0, y0), (x1, y1) in itertools.pairwise(wall):
            if not (visible(x0, y0) or visible(x1, y1)):
                continue
            h = scene.wall_height
            color = _shade(WALL, math.atan2(y1 - y0, x1 - x0) + 0.5 * math.pi, heading)
            upright.append(([(x0, y0, 0.0), (x1, y1, 0.0), (x1, y1, h), (x0, y0, h)], color))
    for end in (0, -1):  # the flat walls closing both ends
        (x0, y0), (x1, y1) = scene.left_wall[end], scene.right_wall[end]
        if visible(x0, y0) or visible(x1, y1):
            h = scene.wall_height
            upright.append(([(x0, y0, 0.0), (x1, y1, 0.0), (x1, y1, h), (x0, y0, h)], WALL_TOP))
    for ob in scene.obstacles:
        if any(visible(x, y) for x, y in ob):
            upright += _prism(list(ob), scene.obstacle_height, OBSTACLE, OBSTACLE_TOP)
    for (x0, y0), (x1, y1), color in scene.lines:
        dx, dy = x1 - x0, y1 - y0
        n = math.hypot(dx, dy) or 1.0
        ox, oy = -dy / n * 0.015, dx / n * 0.015  # 3 cm wide tape on the floor
        quad = [(x0 + ox, y0 + oy, 0.0), (x1 + ox, y1 + oy, 0.0)]
        quad += [(x1 - ox, y1 - oy, 0.0), (x0 - ox, y0 - oy, 0.0)]
        floor.append((quad, color))
    x1r, y1r, phi1 = pose1
    ring = [
        (x1r + scene.robot_radius * math.cos(phi1 + k * math.pi / 6),
         y1r + scene.robot_radius * math.sin(phi1 + k * math.pi / 6))
        for k in range(12)
    ]  # fmt: skip
    upright += _prism(ring, scene.robot_height, ROBOT, ROBOT_TOP)
    axis = math.atan2(y1r - cy, x1r - cx)
    mid = (0.5 * (x1r + cx), 0.5 * (y1r + cy))
    sponge = _box(mid[0], mid[1], axis, scene.sponge_half_length, scene.sponge_half_width)
    upright += _prism(sponge, scene.sponge_height, SPONGE, SPONGE_TOP)
    return _project(floor, camera, pose2), _project(upright, camera, pose2)


def _project(
    faces: list[tuple[list[Point3], Color]], camera: Camera, pose: tuple[float, float, float]
) -> list[Polygon]:
    """Faces in pixels, far to near by their mean depth; faces behind the camera dropped."""
    out = []
    for world, color in faces:
        cam = _clip_near([camera.to_camera(pose, p) for p in world], camera.near)
        if len(cam) < 3:
            continue
        depth = sum(p[2] for p in cam) / len(cam)
        out.append((depth, [camera.to_pixel(p) for p in cam], color))
    out.sort(key=lambda f: -f[0])
    return [(pts, color) for _, pts, color in out]
