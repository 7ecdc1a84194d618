"""The ego car's route: a random walk over the road grid, driven in the right-hand lane.

At each intersection the car goes straight or turns (an arc tangent to the incoming and outgoing
lane lines), on multi-lane roads it sometimes changes lane, and at some intersections it stops at
the stop line. The path is sampled densely (`STEP`) in grid coordinates, then bent into the world
by the grid's warp; arclength, heading and curvature are measured on the world path. Edges are
generated one after another from one random stream, so a longer route starts exactly as a shorter
one does (a sequence of 100 frames is the start of the same sequence with 800).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .profiles import Profile
from .random_streams import Stream, generator
from .road_grid import AXIS_V, RoadGrid

STEP = 0.25  # metres between path samples (grid coordinates)
STOP_LINE_GAP = 2.5  # metres between the stop line and the crossing road's curb


@dataclass
class RouteEdge:
    """One drive along grid line `line` of `axis`, from crossing line `start_node` to `end_node`."""

    axis: int
    line: int
    direction: int
    start_node: int
    end_node: int
    start_lane: int
    end_lane: int
    turn: str = "straight"  # at end_node: "straight", "left" or "right"
    stop_wait: float = 0.0  # seconds stopped before end_node (0: no stop)
    cruise_speed: float = 10.0
    district: int = 0
    s_range: tuple[float, float] = (0.0, 0.0)  # world arclength of this edge's samples
    stop_s: float | None = None
    node_s: float = 0.0  # world arclength of the sample nearest to the end node


@dataclass
class Route:
    u: np.ndarray
    v: np.ndarray
    x: np.ndarray
    y: np.ndarray
    s: np.ndarray  # world arclength
    yaw: np.ndarray  # world heading, unwrapped
    curvature: np.ndarray  # 1/m, left positive
    edge_index: np.ndarray  # [samples] which edge a sample belongs to
    edges: list[RouteEdge] = field(default_factory=list)


def heading(axis: int, direction: int) -> np.ndarray:
    """Unit heading in grid coordinates of a drive along a line of `axis`."""
    return np.array([direction, 0.0]) if axis == AXIS_V else np.array([0.0, direction])


def right_of(h: np.ndarray) -> np.ndarray:
    return np.array([h[1], -h[0]])


def _node_point(grid: RoadGrid, axis: int, line: int, node: int) -> np.ndarray:
    """Grid point where line `line` of `axis` meets crossing line `node`."""
    along = float(grid.line_position(1 - axis, node))
    across = float(grid.line_position(axis, line))
    return np.array([along, across]) if axis == AXIS_V else np.array([across, along])


def _along(axis: int, point: np.ndarray) -> float:
    return float(point[0] if axis == AXIS_V else point[1])


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


class _Walker:
    """Builds the route edge by edge from one random stream."""

    def __init__(self, grid: RoadGrid, profile: Profile, rng: np.random.Generator):
        self.grid, self.profile, self.rng = grid, profile, rng
        self.pieces_u: list[np.ndarray] = []
        self.pieces_v: list[np.ndarray] = []
        self.pieces_edge: list[np.ndarray] = []
        self.edges: list[RouteEdge] = []
        self.stop_points: list[np.ndarray | None] = []
        self.same_turns = 0
        self.last_turn = "straight"

    def _offset(self, axis: int, line: int, lane: int) -> float:
        return float(self.grid.section(axis, line).lane_centre(lane))

    def _lanes(self, axis: int, line: int) -> int:
        return int(self.grid.section(axis, line).lanes)

    def _right_block(self, axis: int, line: int, direction: int, start: int, end: int) -> tuple[int, int]:
        low = min(start, end)
        if axis == AXIS_V:  # driving along u on line v = V_line
            return (low, line - 1) if direction > 0 else (low, line)
        return (line, low) if direction > 0 else (line - 1, low)

    def _turn_radius(self, turn: str) -> float:
        d = self.profile.driving
        return float(self.rng.uniform(*(d.right_turn_radius if turn == "right" else d.left_turn_radius)))

    def walk(self, target_length: float) -> None:
        rng, grid, driving = self.rng, self.grid, self.profile.driving
        axis = int(rng.integers(0, 2))
        direction = int(rng.choice([-1, 1]))
        line, start_node = 0, 0
        lane = self._lanes(axis, line) - 1
        start_along = 0.5 * (
            _along(axis, _node_point(grid, axis, line, 0)) + _along(axis, _node_point(grid, axis, line, direction))
        )
        length = 0.0
        while length < target_length:
            end_node = start_node + direction
            h, r = heading(axis, direction), right_of(heading(axis, direction))
            node = _node_point(grid, axis, line, end_node)
            node_along = _along(axis, node)
            lanes = self._lanes(axis, line)
            district_index = int(grid.district(*self._right_block(axis, line, direction, start_node, end_node)))
            district = grid.districts[district_index]

            p = np.array([driving.straight_probability, driving.left_probability, driving.right_probability])
            turn = ["straight", "left", "right"][int(rng.choice(3, p=p / p.sum()))]
            if turn != "straight" and turn == self.last_turn and self.same_turns >= 2:
                turn = "straight"  # never circle one block for ever
            radius = self._turn_radius(turn) if turn != "straight" else 0.0
            wants_change = lanes > 1 and rng.random() < driving.lane_change_probability
            change_length = float(rng.uniform(*driving.lane_change_length))
            change_place = float(rng.random())
            random_lane = int(rng.integers(0, lanes))

            if turn != "straight":
                h2 = np.array([-h[1], h[0]]) if turn == "left" else right_of(h)
                new_axis, new_line = 1 - axis, end_node
                new_dir = int(np.sign(h2[0] if new_axis == AXIS_V else h2[1]))
                new_lane = self._lanes(new_axis, new_line) - 1 if turn == "right" else 0
                o2 = self._offset(new_axis, new_line, new_lane)
                end_along = node_along + direction * ((-o2 if turn == "right" else o2) - radius)
                if (end_along - start_along) * direction < 25.0:
                    turn = "straight"  # no room for the turn on a short edge
            if turn == "straight":
                end_along = node_along
                new_axis, new_line, new_dir = axis, line, direction

            # the lane at the end of the straight part: the turn's lane, or a chosen change
            end_lane = {"right": lanes - 1, "left": 0}.get(turn, random_lane if wants_change else lane)
            straight = (end_along - start_along) * direction
            if end_lane != lane and straight < change_length + 15.0:
                end_lane = lane  # no room to change lane: turn from the lane the car is in
            if turn == "straight":
                new_lane = end_lane
            o_start, o_end = self._offset(axis, line, lane), self._offset(axis, line, end_lane)

            n = max(int(np.ceil(straight / STEP)), 1)
            travelled = straight * np.arange(n) / n
            along = start_along + direction * travelled
            begin = 5.0 + change_place * max(straight - change_length - 10.0, 0.0)
            offset = o_start + (o_end - o_start) * _smoothstep((travelled - begin) / change_length)
            across = float(grid.line_position(axis, line))
            centre_line = (
                np.stack([along, np.full(n, across)], 1) if axis == AXIS_V else np.stack([np.full(n, across), along], 1)
            )
            points = centre_line + offset[:, None] * r
            if turn != "straight":
                q = node + o_end * r + o2 * right_of(h2)
                t1, t2 = q - radius * h, q + radius * h2
                centre = t1 + (radius if turn == "right" else -radius) * r
                a1 = np.arctan2(t1[1] - centre[1], t1[0] - centre[0])
                m = max(int(np.ceil(radius * np.pi / 2 / STEP)), 2)
                angles = a1 + (-np.pi / 2 if turn == "right" else np.pi / 2) * np.arange(m) / m
                points = np.concatenate([points, centre + radius * np.stack([np.cos(angles), np.sin(angles)], 1)])
                next_along = _along(new_axis, t2)
            else:
                next_along = node_along

            # a stop at the stop line before the end node
            stop_wait, stop_point = 0.0, None
            stop_draw, wait_draw = rng.random(), rng.random()
            if driving.stop_wait[1] > 0 and stop_draw < district.stop_probability:
                stop_along = node_along - direction * (
                    float(grid.section(1 - axis, end_node).curb_offset) + STOP_LINE_GAP
                )
                if (stop_along - start_along) * direction > 5.0 and (end_along - stop_along) * direction > 0.5:
                    lo, hi = driving.stop_wait
                    stop_wait = lo + wait_draw * (hi - lo)
                    stop_point = np.array([stop_along, across]) if axis == AXIS_V else np.array([across, stop_along])

            index = len(self.edges)
            self.edges.append(
                RouteEdge(
                    axis=axis,
                    line=line,
                    direction=direction,
                    start_node=start_node,
                    end_node=end_node,
                    start_lane=lane,
                    end_lane=end_lane,
                    turn=turn,
                    stop_wait=stop_wait,
                    cruise_speed=float(rng.uniform(*district.cruise_speed)),
                    district=district_index,
                )
            )
            self.stop_points.append(stop_point)
            self.pieces_u.append(points[:, 0])
            self.pieces_v.append(points[:, 1])
            self.pieces_edge.append(np.full(len(points), index))
            length += float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())

            if turn == "straight":
                self.same_turns = 0
            else:
                self.same_turns = self.same_turns + 1 if turn == self.last_turn else 1
            self.last_turn = turn
            axis, line, direction, start_node, lane = (
                new_axis,
                new_line,
                new_dir,
                (line if turn != "straight" else end_node),
                new_lane,
            )
            start_along = next_along


def build_route(grid: RoadGrid, profile: Profile, seed: int, sequence: int, length: float) -> Route:
    """A route of at least `length` metres."""
    walker = _Walker(grid, profile, generator(seed, sequence, Stream.ROUTE))
    walker.walk(length)
    u = np.concatenate(walker.pieces_u)
    v = np.concatenate(walker.pieces_v)
    edge_index = np.concatenate(walker.pieces_edge)
    x, y = grid.to_world(u, v)
    step = np.hypot(np.diff(x), np.diff(y))
    keep = np.concatenate([[True], step > 1e-6])
    u, v, x, y, edge_index = u[keep], v[keep], x[keep], y[keep], edge_index[keep]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    yaw = np.unwrap(np.arctan2(np.gradient(y, s), np.gradient(x, s)))
    window = 13  # ~3 m: curvature from a smoothed heading
    kernel = np.ones(window) / window
    yaw_smooth = np.convolve(np.pad(yaw, window // 2, mode="edge"), kernel, mode="valid")
    curvature = np.gradient(yaw_smooth, s)
    route = Route(u=u, v=v, x=x, y=y, s=s, yaw=yaw, curvature=curvature, edge_index=edge_index, edges=walker.edges)
    for k, edge in enumerate(route.edges):
        idx = np.flatnonzero(edge_index == k)
        edge.s_range = (float(s[idx[0]]), float(s[idx[-1]]))
        node = _node_point(grid, edge.axis, edge.line, edge.end_node)
        near = idx[np.argmin(np.hypot(u[idx] - node[0], v[idx] - node[1]))]
        edge.node_s = float(s[near])
        stop = walker.stop_points[k]
        if stop is not None:
            edge.stop_s = float(s[idx[np.argmin(np.hypot(u[idx] - stop[0], v[idx] - stop[1]))]])
    return route
