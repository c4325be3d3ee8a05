"""The floor plan the robot knows, and paths on it.

:class:`OccupancyGrid` is the robot's map of where it may drive: the room's walls (or, outdoors,
the edge of the area it explores) and the obstacles that stand in its way (those whose base is
below :data:`OBSTACLE_MAX_BASE_M`), inflated by the robot's radius. The smart objects are never
on it: finding them is the mission's work.

A cell is free when the robot's disc, centred anywhere in the cell, touches no obstacle and no
wall (a conservative inflation: the free cells' union is inside the true free space), so a path
whose every point lies in free cells is collision free.

Planning is Dijkstra's algorithm on the 8-connected graph of free cells (a diagonal step only
where both cells beside it are free), run by :func:`scipy.sparse.csgraph.dijkstra`; the grid path
is then shortened to few waypoints by line of sight (string pulling). :func:`distance_map` gives
the path length to every cell from one Dijkstra run, so the cost of many candidate stations is a
single call; the last run is cached on the grid, so planning a path after it is free.
"""

from __future__ import annotations

import math

import numpy as np

from wsrn.errors import PlanningError
from wsrn.world import Scenario

__all__ = [
    "OccupancyGrid",
    "plan_path",
    "distance_map",
    "path_length",
    "DEFAULT_RESOLUTION_M",
    "OBSTACLE_MAX_BASE_M",
]

#: Side of a grid cell.
DEFAULT_RESOLUTION_M = 0.05
#: Obstacles whose lowest point is below this height stand in the robot's way (a table top at
#: 0.75 m over open legs counts too: the robot's mast would hit it).
OBSTACLE_MAX_BASE_M = 1.0
_SQRT2 = math.sqrt(2.0)


class OccupancyGrid:
    """A 2-D occupancy grid of the floor plan, obstacles inflated by the robot's radius.

    Cell ``(i, j)`` (row ``i`` along y, column ``j`` along x) covers
    ``[j r, (j + 1) r] x [i r, (i + 1) r]`` with ``r`` the resolution; the grid's origin is
    ``(0, 0)``.

    Parameters
    ----------
    free : (H, W) bool array
        True where the robot's centre may be.
    resolution_m : float
    robot_radius_m : float
        The inflation the grid was built with (for reference).
    """

    def __init__(self, free: np.ndarray, resolution_m: float, robot_radius_m: float = 0.0) -> None:
        free = np.asarray(free, bool)
        if free.ndim != 2 or min(free.shape) < 1:
            raise ValueError(f"free must be a non-empty (H, W) array, got shape {free.shape}")
        if not resolution_m > 0:
            raise ValueError(f"resolution_m must be > 0, got {resolution_m}")
        self.free = free
        self.resolution_m = float(resolution_m)
        self.robot_radius_m = float(robot_radius_m)
        self._graph = None
        self._nearest: tuple[np.ndarray, np.ndarray] | None = None
        self._last_run: tuple[int, np.ndarray, np.ndarray] | None = None  # start cell, dist, predecessors

    @classmethod
    def from_scenario(
        cls, scenario: Scenario, resolution_m: float = DEFAULT_RESOLUTION_M, robot_radius_m: float | None = None
    ) -> OccupancyGrid:
        """The floor plan of ``scenario``: walls (or the area's edge) and obstacles, inflated.

        Parameters
        ----------
        scenario : Scenario
            ``environment.kind == "room"``: the walls bound ``[0, Lx] x [0, Ly]``; ``"open"``: the
            area's extent is the boundary. Obstacles whose ``lo`` z is below
            :data:`OBSTACLE_MAX_BASE_M` block.
        resolution_m : float
        robot_radius_m : float, optional
            The inflation; default ``scenario.robot.radius_m``.
        """
        r = scenario.robot.radius_m if robot_radius_m is None else float(robot_radius_m)
        if r < 0:
            raise ValueError(f"robot_radius_m must be >= 0, got {r}")
        if not resolution_m > 0:
            raise ValueError(f"resolution_m must be > 0, got {resolution_m}")
        lx, ly = scenario.environment.size_m[:2]
        w, h = math.ceil(lx / resolution_m - 1e-9), math.ceil(ly / resolution_m - 1e-9)
        x0 = np.arange(w) * resolution_m  # cell edges
        y0 = np.arange(h) * resolution_m
        x1, y1 = x0 + resolution_m, y0 + resolution_m
        # every point of the cell at least r inside the boundary
        free = ((y0 >= r - 1e-9) & (y1 <= ly - r + 1e-9))[:, None] & ((x0 >= r - 1e-9) & (x1 <= lx - r + 1e-9))[None, :]
        for ob in scenario.obstacles:
            if ob.lo[2] >= OBSTACLE_MAX_BASE_M:
                continue
            # distance between the cell (a box) and the obstacle's footprint (a box)
            dx = np.maximum(0.0, np.maximum(ob.lo[0] - x1, x0 - ob.hi[0]))
            dy = np.maximum(0.0, np.maximum(ob.lo[1] - y1, y0 - ob.hi[1]))
            free &= np.hypot(dy[:, None], dx[None, :]) >= r - 1e-9
        return cls(free, resolution_m, r)

    # -- geometry -----------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape  # type: ignore[return-value]

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """Integer ``(i, j)`` cells of the points ``xy`` ((2,) or (n, 2)); may lie outside the grid."""
        p = np.asarray(xy, float)
        return np.floor(p[..., ::-1] / self.resolution_m).astype(int)

    def centre_of(self, cells: np.ndarray) -> np.ndarray:
        """Centres ``(x, y)`` of cells ``(i, j)``."""
        c = np.asarray(cells)
        return (c[..., ::-1] + 0.5) * self.resolution_m

    def _inside(self, cells: np.ndarray) -> np.ndarray:
        h, w = self.shape
        return (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)

    def is_free(self, xy: np.ndarray) -> bool | np.ndarray:
        """Whether the robot's centre may be at ``xy`` ((2,) -> bool, (n, 2) -> (n,) bool)."""
        cells = self.cell_of(xy)
        ok = self._inside(cells)
        out = np.zeros(ok.shape, bool)
        c = cells[ok]
        out[ok] = self.free[c[..., 0], c[..., 1]]
        return bool(out) if out.ndim == 0 else out

    def sample(self, field: np.ndarray, xy: np.ndarray, fill: float = np.inf) -> np.ndarray:
        """Values of an (H, W) ``field`` (e.g. a :func:`distance_map`) at the cells of ``xy`` ((n, 2))."""
        cells = self.cell_of(np.asarray(xy, float).reshape(-1, 2))
        ok = self._inside(cells)
        out = np.full(len(cells), fill, float)
        out[ok] = np.asarray(field)[cells[ok, 0], cells[ok, 1]]
        return out

    def nearest_free(self, xy: np.ndarray) -> np.ndarray:
        """``xy`` itself where it is free, else the centre of the nearest free cell.

        Raises
        ------
        PlanningError
            The grid has no free cell.
        """
        p = np.asarray(xy, float).reshape(2)
        if self.is_free(p):
            return p.copy()
        if self._nearest is None:
            if not self.free.any():
                raise PlanningError("the floor plan has no free cell (robot radius too large for the room?)")
            from scipy.ndimage import distance_transform_edt

            _, idx = distance_transform_edt(~self.free, return_indices=True)
            self._nearest = (idx[0], idx[1])
        h, w = self.shape
        i, j = self.cell_of(p)
        i, j = min(max(int(i), 0), h - 1), min(max(int(j), 0), w - 1)
        return self.centre_of(np.array([self._nearest[0][i, j], self._nearest[1][i, j]]))

    def free_points(self, spacing_m: float) -> np.ndarray:
        """Free points of a square lattice of pitch ``spacing_m`` (offset half a pitch from the origin).

        Candidate stations: ``(n, 2)`` array, row by row.
        """
        if not spacing_m > 0:
            raise ValueError(f"spacing_m must be > 0, got {spacing_m}")
        h, w = self.shape
        xs = np.arange(0.5 * spacing_m, w * self.resolution_m, spacing_m)
        ys = np.arange(0.5 * spacing_m, h * self.resolution_m, spacing_m)
        pts = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
        return pts[self.is_free(pts)] if len(pts) else pts.reshape(0, 2)

    def segment_cells(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Every cell ``(i, j)`` the segment ``a``-``b`` passes through, in order ((n, 2) ints)."""
        r = self.resolution_m
        a, b = np.asarray(a, float) / r, np.asarray(b, float) / r
        d = b - a
        ts = [np.array([0.0, 1.0])]
        for k in (0, 1):
            if abs(d[k]) > 1e-12:
                lo, hi = sorted((a[k], b[k]))
                lines = np.arange(math.ceil(lo), math.floor(hi) + 1)
                ts.append((lines - a[k]) / d[k])
        t = np.unique(np.clip(np.concatenate(ts), 0.0, 1.0))
        mids = np.concatenate([[0.0], 0.5 * (t[1:] + t[:-1]), [1.0]])
        cells = np.floor(a[None, ::-1] + mids[:, None] * d[None, ::-1]).astype(int)
        keep = np.ones(len(cells), bool)
        keep[1:] = np.any(cells[1:] != cells[:-1], axis=1)
        return cells[keep]

    def line_of_sight(self, a: np.ndarray, b: np.ndarray, ignore_goal: bool = False) -> bool:
        """Whether the straight segment ``a``-``b`` lies in free cells only.

        ``ignore_goal``: the occupied cells the segment crosses last, up to ``b`` (e.g. an object
        on a shelf, inside the inflated shelf), do not count; the rest must be free.
        """
        cells = self.segment_cells(a, b)
        ok = self._inside(cells)
        ok[ok] = self.free[cells[ok, 0], cells[ok, 1]]
        if ignore_goal:
            free_at = np.flatnonzero(ok)
            ok = ok[: free_at[-1] + 1] if len(free_at) else ok[:0]
        return bool(np.all(ok))

    # -- graph --------------------------------------------------------------------------------
    def graph(self):
        """The 8-connected free-cell graph as a CSR matrix (edge weights: metres), built once."""
        if self._graph is None:
            from scipy.sparse import csr_matrix

            h, w = self.shape
            f = self.free
            ids = np.arange(h * w).reshape(h, w)
            rows, cols, wts = [], [], []
            r = self.resolution_m

            def link(mask: np.ndarray, src: np.ndarray, dst: np.ndarray, weight: float) -> None:
                s, t = src[mask], dst[mask]
                rows.extend((s, t))
                cols.extend((t, s))
                wts.append(np.full(2 * len(s), weight))

            link(f[:, :-1] & f[:, 1:], ids[:, :-1], ids[:, 1:], r)  # x neighbours
            link(f[:-1, :] & f[1:, :], ids[:-1, :], ids[1:, :], r)  # y neighbours
            side = f[:-1, :-1] & f[1:, 1:] & f[:-1, 1:] & f[1:, :-1]  # diagonals cut no corner
            link(side, ids[:-1, :-1], ids[1:, 1:], r * _SQRT2)
            link(side, ids[:-1, 1:], ids[1:, :-1], r * _SQRT2)
            n = h * w
            self._graph = csr_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))),
                                     shape=(n, n))
        return self._graph

    def _dijkstra(self, start_cell: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances and predecessors from ``start_cell`` (cached: the last start only)."""
        from scipy.sparse.csgraph import dijkstra

        node = int(start_cell[0]) * self.shape[1] + int(start_cell[1])
        if self._last_run is None or self._last_run[0] != node:
            dist, pred = dijkstra(self.graph(), directed=True, indices=node, return_predecessors=True)
            self._last_run = (node, dist, pred)
        return self._last_run[1], self._last_run[2]

    def _start(self, start_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The start snapped to free space: ``(point, cell)``."""
        p = np.asarray(start_xy, float).reshape(2)
        q = self.nearest_free(p)
        return q, self.cell_of(q)


def distance_map(grid: OccupancyGrid, start_xy: np.ndarray) -> np.ndarray:
    """Path length (m) on the 8-connected free-cell graph from ``start_xy`` to every cell's centre.

    Parameters
    ----------
    grid : OccupancyGrid
    start_xy : (2,) array
        Where the robot is; outside free space it starts from the nearest free cell (the
        snapping distance is added).

    Returns
    -------
    (H, W) array
        ``inf`` where unreachable (occupied cells included). Read it at points with
        :meth:`OccupancyGrid.sample`. Grid paths overestimate the straight distance by at most
        8 % (1 / cos 22.5 deg); :func:`plan_path`'s shortcut paths are shorter.
    """
    p = np.asarray(start_xy, float).reshape(2)
    q, cell = grid._start(p)
    dist, _ = grid._dijkstra(cell)
    offset = float(np.hypot(*(grid.centre_of(cell) - p)))
    return dist.reshape(grid.shape) + offset


def plan_path(grid: OccupancyGrid, start_xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
    """A collision-free path from ``start_xy`` to ``goal_xy`` with few waypoints.

    Dijkstra on the 8-connected free-cell graph, then string pulling: from each waypoint the
    farthest later grid point in line of sight (:meth:`OccupancyGrid.line_of_sight`) is the
    next waypoint.

    Parameters
    ----------
    grid : OccupancyGrid
    start_xy : (2,) array
        Outside free space (a pose estimate a little off), the path first goes to the nearest
        free cell.
    goal_xy : (2,) array
        Must be free.

    Returns
    -------
    (k, 2) array
        ``path[0]`` is the start, ``path[-1]`` the goal; every segment (but one from a start
        outside free space) lies in free cells.

    Raises
    ------
    PlanningError
        The goal is not on free floor, or it cannot be reached from the start.
    """
    start = np.asarray(start_xy, float).reshape(2)
    goal = np.asarray(goal_xy, float).reshape(2)
    if not grid.is_free(goal):
        raise PlanningError(
            f"goal ({goal[0]:.3f}, {goal[1]:.3f}) is not on free floor (in an inflated obstacle or "
            "outside the floor plan); try grid.nearest_free(goal)"
        )
    q, cell = grid._start(start)
    _, pred = grid._dijkstra(cell)
    w = grid.shape[1]
    gi, gj = grid.cell_of(goal)
    node, src = int(gi) * w + int(gj), int(cell[0]) * w + int(cell[1])
    if node != src and pred[node] < 0:
        raise PlanningError(
            f"goal ({goal[0]:.3f}, {goal[1]:.3f}) cannot be reached from ({start[0]:.3f}, {start[1]:.3f}) "
            "on the floor plan"
        )
    nodes = [node]
    while nodes[-1] != src:
        nodes.append(int(pred[nodes[-1]]))
    nodes.reverse()
    cells = np.stack(np.divmod(np.array(nodes), w), axis=1)
    pts = grid.centre_of(cells)
    pts[0], pts[-1] = q, goal
    if len(pts) == 1:
        pts = np.vstack([q, goal])
    way = _string_pull(grid, pts)
    if not np.array_equal(q, start):
        way = np.vstack([start, way])
    return way


def _string_pull(grid: OccupancyGrid, pts: np.ndarray) -> np.ndarray:
    """Greedy shortcut of a grid path: keep the farthest point in line of sight, then repeat.

    The farthest visible point is found by doubling the stride, then bisecting (every kept
    segment is checked, so the result is collision free even where visibility is not monotone).
    """
    out = [0]
    n = len(pts)
    i = 0
    while i < n - 1:
        good, step = i + 1, 1
        while good + step < n and grid.line_of_sight(pts[i], pts[good + step]):
            good += step
            step *= 2
        bad = min(good + step, n)  # first index not known visible (n: past the end)
        while bad - good > 1:
            mid = (good + bad) // 2
            if grid.line_of_sight(pts[i], pts[mid]):
                good = mid
            else:
                bad = mid
        out.append(good)
        i = good
    return pts[out]


def path_length(path: np.ndarray) -> float:
    """Length (m) of the polyline ``path`` ((k, 2) array)."""
    p = np.asarray(path, float).reshape(-1, 2)
    return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0
