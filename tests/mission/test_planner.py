"""The floor plan and its paths: collision free, near shortest, typed errors when there is none."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import cache

import numpy as np
import pytest
from scipy.sparse.csgraph import shortest_path

from wsrn.errors import PlanningError, WsrnError
from wsrn.mission._planner import OBSTACLE_MAX_BASE_M, OccupancyGrid, distance_map, path_length, plan_path
from wsrn.world import Obstacle, Robot, Scenario, builtin_scenario

SEED = 0
FINE_STEP_M = 0.001
#: A planned path is at most this much longer than the shortest one.
MAX_STRETCH = 1.1


@cache
def _world(name: str) -> tuple[Scenario, OccupancyGrid]:
    sc = builtin_scenario(name)
    return sc, OccupancyGrid.from_scenario(sc)


def _blocking(sc: Scenario) -> list[Obstacle]:
    return [ob for ob in sc.obstacles if ob.lo[2] < OBSTACLE_MAX_BASE_M]


def _clearance(sc: Scenario, p: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest blocking obstacle footprint or boundary."""
    lx, ly = sc.environment.size_m[:2]
    d = np.minimum.reduce([p[:, 0], p[:, 1], lx - p[:, 0], ly - p[:, 1]])
    for ob in _blocking(sc):
        dx = np.maximum(0.0, np.maximum(ob.lo[0] - p[:, 0], p[:, 0] - ob.hi[0]))
        dy = np.maximum(0.0, np.maximum(ob.lo[1] - p[:, 1], p[:, 1] - ob.hi[1]))
        d = np.minimum(d, np.hypot(dx, dy))
    return d


def _densify(path: np.ndarray, step: float = FINE_STEP_M) -> np.ndarray:
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / step))
        out.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    return np.vstack(out)


def _shortest_reference(sc: Scenario, a: np.ndarray, b: np.ndarray) -> float:
    """A lower bound of the shortest collision-free path, by a visibility graph.

    Each obstacle inflated by the robot's radius is a rounded rectangle; the 12-gon with its
    vertices on the rounded corners (at 0, 45 and 90 degrees of each arc) lies inside it, so the
    shortest path around the 12-gons (exact: a visibility graph over their vertices) is no longer
    than the shortest path around the true inflated obstacles.
    """
    r = sc.robot.radius_m
    lx, ly = sc.environment.size_m[:2]
    polys = []
    for ob in _blocking(sc):
        (x0, y0), (x1, y1) = ob.lo[:2], ob.hi[:2]
        corners = [((x1, y1), 0.0), ((x0, y1), 0.5 * math.pi), ((x0, y0), math.pi), ((x1, y0), 1.5 * math.pi)]
        polys.append(np.array([(cx + r * math.cos(t0 + t), cy + r * math.sin(t0 + t))
                               for (cx, cy), t0 in corners for t in (0.0, 0.25 * math.pi, 0.5 * math.pi)]))
    nodes = [a, b] + [v for poly in polys for v in poly]
    nodes = np.array([v for i, v in enumerate(nodes)
                      if i < 2 or (r - 1e-9 <= v[0] <= lx - r + 1e-9 and r - 1e-9 <= v[1] <= ly - r + 1e-9)])
    n = len(nodes)
    i, j = np.triu_indices(n, 1)
    p, d = nodes[i], nodes[j] - nodes[i]
    visible = np.ones(len(i), bool)
    for poly in polys:  # Cyrus-Beck: does the open segment meet the polygon's interior?
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)  # outward (the vertices run CCW)
        num = np.einsum("kc,kc->k", normals, poly)[None, :] - p @ normals.T  # n.(v - p)
        den = d @ normals.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / den
        enter = np.where(den < 0, t, -np.inf).max(axis=1)
        leave = np.where(den > 0, t, np.inf).min(axis=1)
        outside = np.any((np.abs(den) < 1e-15) & (num < 1e-12), axis=1)  # parallel and outside an edge
        visible &= ~((np.maximum(enter, 0.0) < np.minimum(leave, 1.0) - 1e-9) & ~outside)
    w = np.zeros((n, n))
    w[i[visible], j[visible]] = np.hypot(*d[visible].T)
    return float(shortest_path(w, directed=False, indices=0)[1])


def _pairs(name: str, k: int) -> list[tuple[np.ndarray, np.ndarray]]:
    sc, grid = _world(name)
    stations = [np.array(s, float) for s in sc.robot.stations if grid.is_free(np.array(s, float))]
    pairs = [(np.array(sc.robot.start[:2]), stations[0])] + list(zip(stations[:-1], stations[1:]))[: k // 2]
    cands = grid.free_points(0.5)
    rng = np.random.default_rng(SEED)
    for _ in range(k - len(pairs)):
        s, g = cands[rng.choice(len(cands), 2, replace=False)]
        pairs.append((s, g))
    return pairs


CASES = [("indoor", a, b) for a, b in _pairs("indoor", 12)] + [("warehouse", a, b) for a, b in _pairs("warehouse", 8)]
# the shelves' ends: around shelf 1 by either end, and from the first aisle to the last
CASES += [("warehouse", np.array([30.0, 3.0]), np.array([30.0, 9.0])),
          ("warehouse", np.array([2.0, 3.0]), np.array([52.0, 38.5])),
          ("indoor", np.array([7.0, 1.2]), np.array([9.6, 1.2]))]  # past the bench and the cabinet


@pytest.mark.parametrize("name,start,goal", CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)])
def test_planned_path_is_collision_free_and_near_shortest(name, start, goal):
    sc, grid = _world(name)
    path = plan_path(grid, start, goal)
    assert path.shape[1] == 2 and len(path) >= 2
    assert np.array_equal(path[0], start) and np.array_equal(path[-1], goal)
    dense = _densify(path)
    assert np.all(grid.is_free(dense))  # every point, at 1 mm steps, in a free cell
    assert _clearance(sc, dense).min() >= sc.robot.radius_m - 1e-9  # the robot's disc touches nothing
    ref = _shortest_reference(sc, start, goal)
    length = path_length(path)
    assert ref - 1e-9 <= length <= MAX_STRETCH * ref
    # one Dijkstra run prices every cell (to its centre): the grid path is no shorter than the pulled one
    dist = distance_map(grid, start)
    assert length <= float(grid.sample(dist, goal[None])[0]) + grid.resolution_m / math.sqrt(2) + 1e-9


def test_grid_inflates_walls_and_obstacles_conservatively():
    sc, grid = _world("indoor")
    r = sc.robot.radius_m
    assert grid.shape == (80, 200) and grid.robot_radius_m == r
    assert not grid.is_free(np.array([0.1, 2.0])) and grid.is_free(np.array([0.3, 1.4]))
    assert not grid.is_free(np.array([3.5, 3.5]))  # on the desk
    assert not grid.is_free(np.array([3.5, 3.3 - 0.8 * r])) and grid.is_free(np.array([3.5, 3.3 - 1.5 * r]))
    assert not grid.is_free(np.array([-1.0, 1.0])) and not grid.is_free(np.array([1.0, 40.0]))
    pts = np.random.default_rng(SEED).uniform((0, 0), sc.environment.size_m[:2], size=(20000, 2))
    free = grid.is_free(pts)
    assert free.dtype == bool and free.shape == (20000,) and 0.5 < free.mean() < 0.95
    assert _clearance(sc, pts[free]).min() >= r - 1e-9  # a free cell is free everywhere
    assert _clearance(sc, pts[~free]).max() < r + grid.resolution_m * math.sqrt(2)  # and tight


def test_open_area_and_obstacles_above_the_robot():
    sc = builtin_scenario("outdoor")
    high = Obstacle("awning", (4.0, 2.0, 2.0), (6.0, 6.0, 2.5))
    low = Obstacle("crate", (8.0, 3.5, 0.0), (9.0, 4.5, 0.6))
    sc = replace(sc, obstacles=(high, low))
    grid = OccupancyGrid.from_scenario(sc, resolution_m=0.1, robot_radius_m=0.3)
    assert grid.shape == (80, 150) and grid.robot_radius_m == 0.3
    assert grid.is_free(np.array([5.0, 4.0]))  # under the awning
    assert not grid.is_free(np.array([8.5, 4.0])) and not grid.is_free(np.array([8.5, 3.25]))
    assert not grid.is_free(np.array([0.2, 4.0])) and not grid.is_free(np.array([7.0, 7.8]))  # the area's edge
    path = plan_path(grid, np.array([7.0, 4.0]), np.array([10.0, 4.0]))
    assert len(path) > 2 and np.all(grid.is_free(_densify(path)))


def _split_room() -> tuple[Scenario, OccupancyGrid]:
    sc = builtin_scenario("indoor")
    wall = Obstacle("partition", (5.0, 0.0, 0.0), (5.1, 4.0, 2.5), material="concrete")
    sc = replace(sc, obstacles=(*sc.obstacles, wall))
    return sc, OccupancyGrid.from_scenario(sc)


def test_unreachable_goals_raise_the_typed_error():
    _, grid = _split_room()
    with pytest.raises(PlanningError, match="cannot be reached"):
        plan_path(grid, np.array([1.0, 1.4]), np.array([8.0, 1.4]))
    with pytest.raises(PlanningError, match="not on free floor"):
        plan_path(grid, np.array([1.0, 1.4]), np.array([5.05, 1.4]))
    with pytest.raises(WsrnError):
        plan_path(grid, np.array([1.0, 1.4]), np.array([12.0, 1.4]))
    dist = distance_map(grid, np.array([1.0, 1.4]))
    assert dist.shape == grid.shape
    left, right = grid.sample(dist, np.array([[4.0, 1.4], [8.0, 1.4]]))
    assert np.isfinite(left) and right == np.inf
    assert np.all(np.isinf(dist[~grid.free]))
    blocked = OccupancyGrid(np.zeros((4, 4), bool), 0.1)
    with pytest.raises(PlanningError, match="no free cell"):
        distance_map(blocked, np.array([0.2, 0.2]))


def test_start_off_the_free_floor_is_snapped():
    sc, grid = _world("indoor")
    start = np.array([3.5, 3.25])  # in the desk's inflated margin (a pose estimate a little off)
    assert not grid.is_free(start)
    snapped = grid.nearest_free(start)
    assert grid.is_free(snapped) and float(np.hypot(*(snapped - start))) < sc.robot.radius_m
    path = plan_path(grid, start, np.array([8.0, 2.0]))
    assert np.array_equal(path[0], start) and np.array_equal(path[1], snapped)
    assert np.all(grid.is_free(_densify(path[1:])))
    assert np.array_equal(grid.nearest_free(np.array([1.0, 1.0])), [1.0, 1.0])


def test_free_points_lattice_and_line_of_sight():
    sc, grid = _world("indoor")
    pts = grid.free_points(1.0)
    assert pts.shape[1] == 2 and np.all(grid.is_free(pts))
    assert np.allclose(np.mod(pts - 0.5, 1.0), 0.0)
    assert len(pts) == 35  # 40 lattice points, 5 within the desk, the cabinet and the bench margins
    with pytest.raises(ValueError, match="spacing_m"):
        grid.free_points(0.0)
    a, on_desk = np.array([3.5, 2.0]), np.array([3.5, 3.5])
    assert grid.line_of_sight(a, np.array([8.0, 2.0]))
    assert not grid.line_of_sight(a, on_desk)
    assert grid.line_of_sight(a, on_desk, ignore_goal=True)  # an object on the desk is in view
    assert not grid.line_of_sight(np.array([1.0, 1.4]), np.array([9.0, 0.3]), ignore_goal=False)


def test_segment_cells_are_exactly_the_cells_crossed():
    grid = OccupancyGrid(np.ones((40, 60), bool), 0.05)
    rng = np.random.default_rng(SEED)
    for _ in range(200):
        a, b = rng.uniform((0, 0), (3.0, 2.0), size=(2, 2))
        cells = grid.segment_cells(a, b)
        assert np.all(np.abs(np.diff(cells, axis=0)).sum(axis=1) >= 1)
        dense = {tuple(c) for c in grid.cell_of(_densify(np.array([a, b]), 1e-4))}
        got = {tuple(c) for c in cells}
        assert dense <= got and len(got - dense) <= 2  # only cells the segment merely grazes
    # axis-aligned and degenerate segments
    assert grid.segment_cells(np.array([0.01, 0.01]), np.array([0.01, 0.01])).tolist() == [[0, 0]]
    assert grid.segment_cells(np.array([0.01, 0.02]), np.array([0.24, 0.02])).tolist() == [[0, j] for j in range(5)]


def test_robot_radius_is_validated_and_round_trips(tmp_path):
    from wsrn.world import load_scenario, save_scenario

    with pytest.raises(ValueError, match="radius_m"):
        Robot(start=(0.0, 0.0, 0.0), stations=((1.0, 1.0),), radius_m=0.0)
    sc = builtin_scenario("indoor")
    sc = replace(sc, robot=replace(sc.robot, radius_m=0.35))
    save_scenario(sc, tmp_path / "s.toml")
    assert load_scenario(tmp_path / "s.toml") == sc
    assert OccupancyGrid.from_scenario(sc).robot_radius_m == 0.35


def test_path_length_and_grid_validation():
    assert path_length(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]])) == 6.0
    assert path_length(np.zeros((1, 2))) == 0.0 and path_length(np.zeros((0, 2))) == 0.0
    with pytest.raises(ValueError, match="resolution_m"):
        OccupancyGrid(np.ones((2, 2), bool), 0.0)
    with pytest.raises(ValueError, match="resolution_m"):
        OccupancyGrid.from_scenario(builtin_scenario("indoor"), resolution_m=-1.0)
