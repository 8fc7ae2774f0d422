"""Goal geometry shared by the algorithms: headings, blocked-goal memory, random nearby goals
and square spirals.  Everything random comes from the caller's generator."""

from __future__ import annotations

import math
from typing import Iterator

import numpy as np

Point = tuple[float, float]


def offset(origin: Point, heading: float, length: float) -> Point:
    """The point ``length`` [m] from ``origin`` along ``heading`` [rad]."""
    return (origin[0] + length * math.cos(heading), origin[1] + length * math.sin(heading))


def distance(a: Point, b: Point) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


class FailedGoals:
    """Memory of every goal whose navigation failed, so that none is sent again unchanged.

    A candidate within ``tolerance`` [m] of a failed goal counts as blocked, exactly like a
    goal that :meth:`Robot.is_reachable` rejects.  Goals are hashed on a grid of
    ``tolerance`` cells, so a look-up costs the same however many goals have failed.
    """

    def __init__(self, tolerance: float = 0.05):
        self.tolerance = float(tolerance)
        self._cells: dict[tuple[int, int], list[Point]] = {}
        self._count = 0

    def _key(self, p: Point) -> tuple[int, int]:
        return (math.floor(p[0] / self.tolerance), math.floor(p[1] / self.tolerance))

    def add(self, goal: Point) -> None:
        g = (float(goal[0]), float(goal[1]))
        self._cells.setdefault(self._key(g), []).append(g)
        self._count += 1

    def __contains__(self, goal: Point) -> bool:
        kx, ky = self._key(goal)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for g in self._cells.get((kx + dx, ky + dy), ()):
                    if distance(goal, g) < self.tolerance:
                        return True
        return False

    def __len__(self) -> int:
        return self._count


def in_bounds(point: Point, bounds) -> bool:
    (xmin, ymin), (xmax, ymax) = bounds
    return xmin <= point[0] <= xmax and ymin <= point[1] <= ymax


def random_nearby_goal(robot, rng: np.random.Generator, accept, radius: float = 1.0,
                       growth: float = 0.5, draws_per_growth: int = 5,
                       max_draws: int = 400, min_distance: float = 0.2) -> Point | None:
    """A uniformly random goal in a box of half-width ``radius`` [m] around the robot.

    Like the MAPIR plume-tracking code, the box grows by ``growth`` [m] after every
    ``draws_per_growth`` rejected draws.  A draw is kept when ``accept(goal)`` is true (the
    caller checks reachability and its failed-goal memory) and it is at least
    ``min_distance`` [m] away.  Returns None after ``max_draws`` rejections.
    """
    x, y, _ = robot.pose
    (xmin, ymin), (xmax, ymax) = robot.bounds
    r = radius
    for n in range(max_draws):
        if n and n % draws_per_growth == 0:
            r += growth
        lo_x, hi_x = max(xmin, x - r), min(xmax, x + r)
        lo_y, hi_y = max(ymin, y - r), min(ymax, y + r)
        goal = (float(rng.uniform(lo_x, hi_x)), float(rng.uniform(lo_y, hi_y)))
        if distance(goal, (x, y)) >= min_distance and accept(goal):
            return goal
    return None


def spiral_leg_lengths(initial: float, increment: float) -> Iterator[float]:
    """Side lengths [m] of the square spiral: ``initial``, then each length twice, growing by
    ``increment`` every two sides: L, L+d, L+d, L+2d, L+2d, ...  (1.0, 1.4, 1.4, 1.8, ...)."""
    j = 1
    while True:
        yield initial + increment * (j // 2)
        j += 1


class SquareSpiral:
    """Vertices of an outward, clockwise square spiral, computed ahead of time.

    Parameters
    ----------
    centre : (x, y)
        Start point [m].
    heading : float
        Robot heading at the start [rad].  Every side turns 90 degrees right of the previous
        one, the first one right of ``heading`` (MAPIR: ``L (sin psi, -cos psi)``).
    initial, increment : float
        First side length and growth every two sides [m].
    diagonal_start : bool
        Ferri et al.'s Spiral starts with a diagonal leg to the corner of the first square
        (length ``initial * sqrt(2)`` at 45 degrees to the left of ``heading``); the square
        sides then follow, starting with ``initial`` at 90 degrees right of the diagonal.

    The vertices depend only on the plan, never on where the robot ended up, so a skipped
    (blocked) vertex does not distort the rest of the spiral.
    """

    def __init__(self, centre: Point, heading: float, initial: float, increment: float,
                 diagonal_start: bool = False):
        self.centre = (float(centre[0]), float(centre[1]))
        self._lengths = spiral_leg_lengths(initial, increment)
        self._vertex = self.centre
        self.legs = 0
        if diagonal_start:
            self._heading = heading + math.pi / 4
            self._pending_diagonal = initial * math.sqrt(2.0)
            # The next side after the diagonal turns right of the diagonal's heading.
        else:
            self._heading = heading        # the first side already turns right of `heading`
            self._pending_diagonal = None

    def next_vertex(self) -> tuple[Point, float]:
        """The next vertex [m] and the length of the leg leading to it [m]."""
        if self._pending_diagonal is not None:
            length, self._pending_diagonal = self._pending_diagonal, None
        else:
            self._heading -= math.pi / 2
            length = next(self._lengths)
        self._vertex = offset(self._vertex, self._heading, length)
        self.legs += 1
        return self._vertex, length
