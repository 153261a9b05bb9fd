"""The course: corridor geometry, obstacles, the lines of the task, collisions and progress.

A course is a corridor of constant width around a centreline made of straights and arcs,
closed by flat walls at both ends, with convex obstacles standing in it. Geometry questions are
answered through the centreline: a point's station (distance along the centreline) and lateral
offset (+ left) come from projecting it onto the nearest piece, which is exact for a tube and
costs a handful of float operations per piece.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocols import ROOT


class CourseError(ValueError):
    """A course file that cannot be used; the message names the offending entry."""


@dataclass(frozen=True, slots=True)
class Piece:
    """One piece of the centreline: a straight (radius 0) or an arc.

    ``x0, y0, heading0`` are the start pose, ``s0`` the start station, ``length`` in m. For an arc
    ``turn`` is the signed angle in rad (+ left), ``cx, cy`` its centre and ``radius`` > 0.
    """

    s0: float
    length: float
    x0: float
    y0: float
    heading0: float
    turn: float
    radius: float
    cx: float
    cy: float

    def pose_at(self, ds: float) -> tuple[float, float, float]:
        """Point and heading ``ds`` m into the piece."""
        if self.radius == 0.0:
            c, s = math.cos(self.heading0), math.sin(self.heading0)
            return self.x0 + ds * c, self.y0 + ds * s, self.heading0
        sign = 1.0 if self.turn > 0 else -1.0
        heading = self.heading0 + sign * ds / self.radius
        # The start point sits at angle heading0 - sign*pi/2 seen from the centre.
        ang = heading - sign * math.pi / 2
        return self.cx + self.radius * math.cos(ang), self.cy + self.radius * math.sin(ang), heading

    def project(self, x: float, y: float) -> tuple[float, float]:
        """(distance into the piece, lateral offset + left) of a point; the distance may fall
        outside [0, length] when the point is beyond the piece's ends."""
        if self.radius == 0.0:
            c, s = math.cos(self.heading0), math.sin(self.heading0)
            dx, dy = x - self.x0, y - self.y0
            return dx * c + dy * s, dy * c - dx * s
        sign = 1.0 if self.turn > 0 else -1.0
        dx, dy = x - self.cx, y - self.cy
        r = math.hypot(dx, dy)
        start = self.heading0 - sign * math.pi / 2
        swept = sign * (math.atan2(dy, dx) - start)
        swept = (swept + math.pi) % (2 * math.pi) - math.pi  # in [-pi, pi)
        if swept < -0.5 * (2 * math.pi - abs(self.turn)):
            swept += 2 * math.pi
        return swept * self.radius, sign * (self.radius - r)


@dataclass(frozen=True, slots=True)
class Obstacle:
    """A convex polygon standing in the corridor (vertices counter-clockwise, m)."""

    name: str
    vertices: tuple[tuple[float, float], ...]
    box: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax

    def distance(self, x: float, y: float) -> float:
        """Distance from a point to the polygon, 0 inside."""
        inside = True
        best = math.inf
        n = len(self.vertices)
        for i in range(n):
            ax, ay = self.vertices[i]
            bx, by = self.vertices[(i + 1) % n]
            ex, ey = bx - ax, by - ay
            px, py = x - ax, y - ay
            if ex * py - ey * px < 0.0:
                inside = False
            t = (px * ex + py * ey) / (ex * ex + ey * ey)
            t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
            best = min(best, math.hypot(px - t * ex, py - t * ey))
        return 0.0 if inside else best


@dataclass(frozen=True)
class Course:
    """A loaded, validated course."""

    name: str
    width: float
    pieces: tuple[Piece, ...]
    obstacles: tuple[Obstacle, ...]
    start_station: float
    line2_station: float
    point3_station: float
    finish_station: float
    route_offsets: tuple[tuple[float, float], ...]
    source_text: str
    sha256: str

    @property
    def length(self) -> float:
        """Length of the centreline, m."""
        last = self.pieces[-1]
        return last.s0 + last.length

    def pose_at(self, station: float) -> tuple[float, float, float]:
        """Centreline point and heading at a station (clamped to the centreline)."""
        station = min(max(station, 0.0), self.length)
        for piece in self.pieces:
            if station <= piece.s0 + piece.length:
                return piece.pose_at(station - piece.s0)
        return self.pieces[-1].pose_at(self.pieces[-1].length)  # pragma: no cover

    def locate(self, x: float, y: float, near: int = -1) -> tuple[float, float]:
        """(station, lateral offset + left) of a point, through the nearest centreline piece.

        ``near``: index of the piece the point was on a moment ago; that piece and its two
        neighbours are tried first. -1 (or a point within half a width of two legs) tries all.
        """
        s, lat, _ = self._locate(x, y, near)
        return s, lat

    def piece_index(self, station: float) -> int:
        """Index of the piece holding a station."""
        for i, piece in enumerate(self.pieces):
            if station <= piece.s0 + piece.length:
                return i
        return len(self.pieces) - 1

    def _locate(self, x: float, y: float, near: int) -> tuple[float, float, int]:
        pieces = self.pieces
        last = len(pieces) - 1
        if near >= 0:
            # A smooth tube: the pieces' valid regions (between the normals at their ends) do
            # not overlap near the centreline, so the first valid piece around the hint is it.
            for i in (near, near + 1, near - 1):
                if 0 <= i <= last:
                    piece = pieces[i]
                    t, lat = piece.project(x, y)
                    if (t >= 0.0 or i == 0) and (t <= piece.length or i == last):
                        return piece.s0 + t, lat, i
        best_lat = math.inf
        best_s = 0.0
        best_i = -1
        for i in range(last + 1):
            piece = pieces[i]
            t, lat = piece.project(x, y)
            if (t < 0.0 and i > 0) or (t > piece.length and i < last):
                continue
            if abs(lat) < abs(best_lat):
                best_lat, best_s, best_i = lat, piece.s0 + t, i
        if best_i >= 0:
            return best_s, best_lat, best_i
        # Beyond every piece's ends (only outside sharp corners): the nearest end point.
        dmin = math.inf
        for i, piece in enumerate(pieces):
            for t in (0.0, piece.length):
                px, py, _ = piece.pose_at(t)
                d = math.hypot(x - px, y - py)
                if d < dmin:
                    dmin, best_s, best_lat, best_i = d, piece.s0 + t, d, i
        return best_s, best_lat, best_i

    def circle_hit(self, x: float, y: float, radius: float, near: int = -1) -> str | None:
        """What a disc of ``radius`` m at (x, y) touches: ``"wall"``, an obstacle's name, or None.
        ``near`` as for :meth:`locate`."""
        station, lat, _ = self._locate(x, y, near)
        half = 0.5 * self.width
        if abs(lat) > half and near >= 0:  # beyond the wall of the hinted leg: make sure
            station, lat, _ = self._locate(x, y, -1)
        if abs(lat) + radius > half or station - radius < 0.0 or station + radius > self.length:
            return "wall"
        for ob in self.obstacles:
            xmin, ymin, xmax, ymax = ob.box
            if x + radius < xmin or x - radius > xmax or y + radius < ymin or y - radius > ymax:
                continue
            if ob.distance(x, y) < radius:
                return ob.name
        return None

    def route_offset(self, station: float) -> float:
        """The practised driver's lateral offset (m, + left) at a station."""
        pts = self.route_offsets
        if station <= pts[0][0]:
            return pts[0][1]
        for (s0, o0), (s1, o1) in itertools.pairwise(pts):
            if station <= s1:
                return o0 + (o1 - o0) * (station - s0) / (s1 - s0)
        return pts[-1][1]

    def route(self, spacing: float = 0.02) -> NDArray[np.float64]:
        """The practised driver's route as a dense polyline (N, 2) from the start to the end, m."""
        stations = np.arange(self.start_station, self.length, spacing)
        pts = []
        for s in stations.tolist():
            x, y, h = self.pose_at(s)
            o = self.route_offset(s)
            pts.append((x - o * math.sin(h), y + o * math.cos(h)))
        return np.array(pts)

    def walls(self, spacing: float = 0.05) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Left and right walls as polylines (N, 2), for drawing."""
        half = 0.5 * self.width
        stations = np.append(np.arange(0.0, self.length, spacing), self.length)
        left, right = [], []
        for s in stations.tolist():
            x, y, h = self.pose_at(s)
            nx, ny = -math.sin(h), math.cos(h)
            left.append((x + half * nx, y + half * ny))
            right.append((x - half * nx, y - half * ny))
        return np.array(left), np.array(right)

    def line_segment(self, station: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """End points (left, right) of the line across the corridor at a station."""
        x, y, h = self.pose_at(station)
        half = 0.5 * self.width
        nx, ny = -math.sin(h), math.cos(h)
        return (x + half * nx, y + half * ny), (x - half * nx, y - half * ny)


def _number(table: dict[str, Any], key: str, path: str, *, positive: bool = False) -> float:
    if key not in table:
        raise CourseError(f"{path}.{key}: missing")
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise CourseError(f"{path}.{key}: must be a number, got {value!r}")
    if positive and value <= 0:
        raise CourseError(f"{path}.{key}: must be > 0, got {value}")
    return float(value)


def _known(table: dict[str, Any], path: str, keys: set[str]) -> None:
    """Refuse a key the course format does not know (a misspelt one would be ignored)."""
    unknown = sorted(set(table) - keys)
    if unknown:
        where = f"{path}.{unknown[0]}" if path else unknown[0]
        raise CourseError(f"{where}: unknown key (known: {', '.join(sorted(keys))})")


def _points(value: Any, path: str, minimum: int) -> list[tuple[float, float]]:
    if not isinstance(value, list) or len(value) < minimum:
        raise CourseError(f"{path}: must be a list of at least {minimum} [x, y] pairs")
    out = []
    for i, p in enumerate(value):
        ok = isinstance(p, list) and len(p) == 2
        if not ok or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in p):
            raise CourseError(f"{path}[{i}]: must be a pair of numbers, got {p!r}")
        out.append((float(p[0]), float(p[1])))
    return out


def parse_course(text: str, source: str = "course") -> Course:
    """Build a course from TOML text; :class:`CourseError` names the first bad entry."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CourseError(f"{source}: not valid TOML: {exc}") from None
    _known(data, "", {"name", "width", "origin", "centerline", "stations", "obstacles", "route"})
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise CourseError("name: must be a non-empty string")
    width = _number(data, "width", "course", positive=True)
    origin = data.get("origin")
    if not isinstance(origin, dict):
        raise CourseError("origin: missing table")
    _known(origin, "origin", {"x", "y", "heading_deg"})
    x = _number(origin, "x", "origin")
    y = _number(origin, "y", "origin")
    heading = math.radians(_number(origin, "heading_deg", "origin"))
    raw = data.get("centerline")
    if not isinstance(raw, list) or not raw:
        raise CourseError("centerline: must be a non-empty list of pieces")
    pieces: list[Piece] = []
    s = 0.0
    for i, entry in enumerate(raw):
        path = f"centerline[{i}]"
        if not isinstance(entry, dict):
            raise CourseError(f"{path}: must be a table")
        if "straight" in entry or "arc_radius" in entry:
            _known(entry, path, {"straight"} if "straight" in entry else {"arc_radius", "turn_deg"})
        if "straight" in entry:
            length = _number(entry, "straight", path, positive=True)
            piece = Piece(s, length, x, y, heading, 0.0, 0.0, x, y)
        elif "arc_radius" in entry:
            radius = _number(entry, "arc_radius", path, positive=True)
            turn = math.radians(_number(entry, "turn_deg", path))
            if not 0 < abs(turn) < 2 * math.pi:
                raise CourseError(f"{path}.turn_deg: must be non-zero and below 360 in size")
            if radius <= 0.5 * width:
                raise CourseError(
                    f"{path}.arc_radius: must exceed half the width ({0.5 * width} m)"
                )
            sign = 1.0 if turn > 0 else -1.0
            cx, cy = x - sign * radius * math.sin(heading), y + sign * radius * math.cos(heading)
            piece = Piece(s, radius * abs(turn), x, y, heading, turn, radius, cx, cy)
        else:
            raise CourseError(f"{path}: needs 'straight' or 'arc_radius' and 'turn_deg'")
        pieces.append(piece)
        x, y, heading = piece.pose_at(piece.length)
        s += piece.length
    total = s
    stations = data.get("stations")
    if not isinstance(stations, dict):
        raise CourseError("stations: missing table")
    _known(stations, "stations", {"start", "line2", "point3", "finish"})
    st = {k: _number(stations, k, "stations") for k in ("start", "line2", "point3", "finish")}
    order = [st["start"], st["line2"], st["point3"], st["finish"]]
    if not (0.0 < order[0] < order[1] < order[2] < order[3] < total):
        raise CourseError(
            f"stations: need 0 < start < line2 < point3 < finish < {total:.3f} (centreline length)"
        )
    obstacles = []
    for i, entry in enumerate(data.get("obstacles", [])):
        path = f"obstacles[{i}]"
        if not isinstance(entry, dict):
            raise CourseError(f"{path}: must be a table")
        _known(entry, path, {"name", "polygon"})
        ob_name = entry.get("name", f"obstacle-{i}")
        vertices = _points(entry.get("polygon"), f"{path}.polygon", 3)
        n = len(vertices)
        for k in range(n):
            ax, ay = vertices[k]
            bx, by = vertices[(k + 1) % n]
            cx, cy = vertices[(k + 2) % n]
            if (bx - ax) * (cy - by) - (by - ay) * (cx - bx) <= 0:
                raise CourseError(f"{path}.polygon: must be convex and counter-clockwise")
        xs, ys = [v[0] for v in vertices], [v[1] for v in vertices]
        obstacles.append(
            Obstacle(str(ob_name), tuple(vertices), (min(xs), min(ys), max(xs), max(ys)))
        )
    route_table = data.get("route", {})
    if not isinstance(route_table, dict):
        raise CourseError("route: must be a table")
    _known(route_table, "route", {"offsets"})
    route = route_table.get("offsets", [[0.0, 0.0], [total, 0.0]])
    offsets = _points(route, "route.offsets", 2)
    if any(b[0] <= a[0] for a, b in itertools.pairwise(offsets)):
        raise CourseError("route.offsets: stations must increase")
    for i, (_, off) in enumerate(offsets):
        if abs(off) >= 0.5 * width:
            raise CourseError(f"route.offsets[{i}]: offset must be inside the corridor")
    return Course(
        name=name,
        width=width,
        pieces=tuple(pieces),
        obstacles=tuple(obstacles),
        start_station=st["start"],
        line2_station=st["line2"],
        point3_station=st["point3"],
        finish_station=st["finish"],
        route_offsets=tuple(offsets),
        source_text=text,
        sha256=hashlib.sha256(text.encode()).hexdigest(),
    )


def load_course(path: str | Path) -> Course:
    """Load a course file; :class:`CourseError` for a missing or bad file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise CourseError(f"{p}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise CourseError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    return parse_course(text, str(p))


COURSES = ROOT / "courses"


def default_course() -> Course:
    """The seed's S-corridor (``protocols/courses/s-corridor.toml``)."""
    return load_course(COURSES / "s-corridor.toml")


def footprint_points(
    q: Sequence[float], robot_radius: float, object_half_length: float, object_half_width: float
) -> list[tuple[str, float, float, float]]:
    """Discs covering both robots and the held object: (what, x, y, radius).

    The object (the squeezed sponge) lies on the segment between the axle centres; it is covered
    by three discs of its half-width at its centre and at +- its half-length.
    """
    x1, y1, x2, y2 = q[0], q[1], q[3], q[4]
    mx, my = 0.5 * (x1 + x2), 0.5 * (y1 + y2)
    dx, dy = x1 - x2, y1 - y2
    n = math.hypot(dx, dy) or 1.0
    ux, uy = dx / n * object_half_length, dy / n * object_half_length
    r = object_half_width
    return [
        ("robot 1", x1, y1, robot_radius),
        ("robot 2", x2, y2, robot_radius),
        ("object", mx, my, r),
        ("object", mx + ux, my + uy, r),
        ("object", mx - ux, my - uy, r),
    ]
