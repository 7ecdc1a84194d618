"""Dynamic agents: cars, trucks, cyclists and pedestrians that move and break the static world.

Every agent moves at a constant speed along one straight grid line (bent by the warp like the
roads), in a lane or on a sidewalk or cycle track, for all time; so agents never appear out of
nowhere, and every one moves between any two frames. The price: an agent placed for a street the
car reaches late in the drive exists from the start, and may be seen early; so the simulator plans
them along a fixed stretch of the drive (`simulator.AGENT_HORIZON_S`), not along the sequence
asked for, and a sequence's agents do not depend on its length. They are placed around the ego
car's route:

- oncoming cars in the opposite lanes of the road the ego car drives,
- a leader ahead and a follower behind in its lane, at about its mean speed on that road, with
  the gap never below a few metres (the follower closes in while the ego car waits at a stop),
- crossing traffic at intersections, timed to pass while the ego car waits at the stop line or
  a few seconds before or after it crosses,
- pedestrians on the sidewalks and cyclists on the cycle tracks of town roads.

`density` scales every count (0: a static world). Meshes are made per frame for the agents in
range, each posed at the moment the spinning beams sweep over it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .block_layout import block_curb_height, block_rect
from .materials import Label, Material, albedo
from .primitives import MeshPart
from .profiles import AgentRates
from .random_streams import Stream, generator
from .road_grid import AXIS_U, AXIS_V, RoadGrid
from .road_users import car_meshes, cyclist_meshes, pedestrian_meshes, truck_meshes
from .route import Route
from .terrain import Terrain
from .trajectory import Trajectory

CAR, TRUCK, CYCLIST, PEDESTRIAN = 0, 1, 2, 3
MIN_GAP = (7.0, 14.0)  # metres between the ego car and its leader or follower
CROSSING_CLEARANCE = (2.5, 9.0)  # seconds before or after the ego car is in the intersection
SIDEWALK_SPAN = 60.0  # metres beyond a run that pedestrians may start from


@dataclass
class AgentPlans:
    """Structure of arrays, one entry per agent."""

    kind: np.ndarray
    axis: np.ndarray  # of the grid line it moves along
    line: np.ndarray
    direction: np.ndarray  # +1 / -1 along the line
    offset: np.ndarray  # metres to the right of its own heading, from the line's centre
    along0: np.ndarray  # along-line coordinate at time t0
    t0: np.ndarray
    speed: np.ndarray
    length: np.ndarray
    width: np.ndarray
    height: np.ndarray
    albedo: np.ndarray
    on_sidewalk: np.ndarray

    def __len__(self) -> int:
        return len(self.kind)

    @staticmethod
    def from_rows(rows: list[dict]) -> AgentPlans:
        names = AgentPlans.__dataclass_fields__
        if not rows:
            return AgentPlans(
                **{
                    n: np.zeros(
                        0,
                        dtype=bool
                        if n == "on_sidewalk"
                        else np.int64
                        if n in ("kind", "axis", "line", "direction")
                        else np.float64,
                    )
                    for n in names
                }
            )
        return AgentPlans(**{n: np.array([r[n] for r in rows]) for n in names})


def _ego_along(route: Route, trajectory: Trajectory, axis: int, t: np.ndarray) -> np.ndarray:
    s = trajectory.arclength(t)
    return np.interp(s, route.s, route.u if axis == AXIS_V else route.v)


class AgentSet:
    def __init__(
        self,
        grid: RoadGrid,
        terrain: Terrain,
        route: Route,
        trajectory: Trajectory,
        rates: AgentRates,
        density: float,
        seed: int,
        sequence: int,
        duration: float,
    ):
        self.grid, self.terrain, self.rates = grid, terrain, rates
        self.seed, self.sequence = seed, sequence
        rows: list[dict] = []
        if density > 0:
            self._plan(route, trajectory, density, duration, rows)
        self.plans = AgentPlans.from_rows(rows)

    # --- planning ------------------------------------------------------------------------------
    def _car(self, rng, rows, axis, line, direction, offset, along0, t0, speed):
        truck = rng.random() < self.rates.truck_share
        rows.append(
            dict(
                kind=TRUCK if truck else CAR,
                axis=axis,
                line=line,
                direction=direction,
                offset=offset,
                along0=along0,
                t0=t0,
                speed=speed,
                length=rng.uniform(8.0, 12.0) if truck else rng.uniform(4.0, 4.9),
                width=2.5 if truck else rng.uniform(1.72, 1.9),
                height=3.8 if truck else rng.uniform(1.4, 1.6),
                albedo=float(albedo(Material.CAR_PAINT, rng.random())),
                on_sidewalk=False,
            )
        )

    def _plan(self, route: Route, trajectory: Trajectory, density: float, duration: float, rows: list[dict]) -> None:
        """Agents for every run of edges on one line that starts within the sequence."""
        rates, grid = self.rates, self.grid
        edges = route.edges
        # runs: consecutive edges on one line in one direction
        runs, start = [], 0
        for k in range(1, len(edges) + 1):
            if k == len(edges) or (edges[k].axis, edges[k].line, edges[k].direction) != (
                edges[start].axis,
                edges[start].line,
                edges[start].direction,
            ):
                runs.append((start, k - 1))
                start = k
        for number, (first, last) in enumerate(runs):
            e0, e1 = edges[first], edges[last]
            t_start = float(trajectory.time_at(e0.s_range[0]))
            if t_start > duration + 1.0:
                break
            t_end = float(trajectory.time_at(e1.node_s))
            rng = generator(self.seed, self.sequence, Stream.AGENTS, number)  # one stream per run
            if t_end - t_start < 1.0:
                continue
            axis, line, d = e0.axis, e0.line, e0.direction
            section = grid.section(axis, line)
            times = np.linspace(t_start, t_end, max(int((t_end - t_start) * 10), 2))
            along = _ego_along(route, trajectory, axis, times)
            progress = d * (along - along[0])
            mean_speed = max(progress[-1] / (times[-1] - times[0]), 2.0)
            run_length = abs(progress[-1]) + 1.0
            ego_offset = float(section.lane_centre(e0.start_lane))

            if rng.random() < rates.leader_probability * density:
                speed = mean_speed * rng.uniform(1.0, 1.15)
                p0 = rng.uniform(*MIN_GAP) + np.max(progress - speed * (times - t_start))
                self._car(rng, rows, axis, line, d, ego_offset, along[0] + d * p0, t_start, speed)
            if rng.random() < rates.follower_probability * density:
                speed = mean_speed * rng.uniform(0.85, 1.0)
                p0 = np.min(progress - speed * (times - t_start)) - rng.uniform(*MIN_GAP)
                self._car(rng, rows, axis, line, d, ego_offset, along[0] + d * p0, t_start, speed)
            for _ in range(rng.poisson(rates.oncoming_per_100m * density * run_length / 100.0)):
                t_meet = rng.uniform(t_start, t_end)
                lane = int(rng.integers(0, int(section.lanes)))
                self._car(
                    rng,
                    rows,
                    axis,
                    line,
                    -d,
                    float(section.lane_centre(lane)),
                    float(_ego_along(route, trajectory, axis, np.array([t_meet]))[0]),
                    t_meet,
                    rng.uniform(*rates.car_speed),
                )
            self._sidewalk_users(rng, rows, axis, line, d, e0, along, t_start, t_end, run_length, density)
            for k in range(first, last + 1):
                self._crossing(rng, rows, trajectory, edges, k, density)

    def _sidewalk_users(self, rng, rows, axis, line, d, edge, along, t_start, t_end, run_length, density) -> None:
        rates, grid = self.rates, self.grid
        # sidewalks only beside blocks with curbs (checked at the run's start)
        low = min(edge.start_node, edge.end_node)
        blocks = [(low, line - 1), (low, line)] if axis == AXIS_V else [(line - 1, low), (line, low)]
        if not any(bool(grid.has_curbs(*b)) for b in blocks):
            return
        section = grid.section(axis, line)
        curb = float(section.curb_offset)
        walk = float(section.sidewalk)
        a_lo, a_hi = min(along[0], along[-1]) - SIDEWALK_SPAN, max(along[0], along[-1]) + SIDEWALK_SPAN
        for side in (-1.0, 1.0):  # +1: right of the ego car's heading
            for kind, rate in ((PEDESTRIAN, rates.pedestrians_per_100m), (CYCLIST, rates.cyclists_per_100m)):
                for _ in range(rng.poisson(rate * density * (run_length + 2 * SIDEWALK_SPAN) / 100.0)):
                    heading = float(rng.choice([-1, 1]))
                    lateral = curb + (rng.uniform(1.0, 1.5) if kind == CYCLIST else walk - rng.uniform(0.5, 1.1))
                    own_direction = int(d * heading)
                    walker = kind == PEDESTRIAN
                    rows.append(
                        dict(
                            kind=kind,
                            axis=axis,
                            line=line,
                            direction=own_direction,
                            offset=side * lateral * heading,
                            along0=rng.uniform(a_lo, a_hi),
                            t0=rng.uniform(t_start, t_end),
                            speed=rng.uniform(0.9, 1.6) if walker else rng.uniform(3.5, 6.0),
                            length=0.5 if walker else 1.75,
                            width=0.5,
                            height=rng.uniform(1.55, 1.9),
                            albedo=float(albedo(Material.CLOTHING, rng.random())),
                            on_sidewalk=True,
                        )
                    )

    def _crossing(self, rng, rows, trajectory, edges, k, density) -> None:
        rates, grid = self.rates, self.grid
        edge = edges[k]
        cross_axis, cross_line = 1 - edge.axis, edge.end_node
        section = grid.section(cross_axis, cross_line)
        width = float(section.curb_offset) + 5.0
        t_in = float(trajectory.time_at(edge.node_s - width))
        t_out = float(trajectory.time_at(edge.node_s + width))
        node_along = float(grid.line_position(edge.axis, edge.line))
        turning_onto = edge.turn != "straight" and k + 1 < len(edges)
        for _ in range(rng.poisson(rates.crossing_per_intersection * density)):
            direction = int(rng.choice([-1, 1]))
            if turning_onto and direction == edges[k + 1].direction:
                direction = -direction  # never drive into the lane the ego car turns into
            if edge.stop_s is not None and edge.stop_wait > 3.0 and rng.random() < 0.7:
                t_stop = float(trajectory.time_at(edge.stop_s))
                t_pass = rng.uniform(t_stop + 1.0, t_stop + edge.stop_wait - 1.0)
            elif rng.random() < 0.5:
                t_pass = t_in - rng.uniform(*CROSSING_CLEARANCE)
            else:
                t_pass = t_out + rng.uniform(*CROSSING_CLEARANCE)
            lane = int(rng.integers(0, int(section.lanes)))
            self._car(
                rng,
                rows,
                cross_axis,
                cross_line,
                direction,
                float(section.lane_centre(lane)),
                node_along,
                t_pass,
                rng.uniform(*rates.car_speed),
            )

    # --- motion --------------------------------------------------------------------------------
    def grid_positions(
        self, t: np.ndarray, index: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Grid u, v and grid heading of agents `index` (all by default) at times t (one per agent)."""
        p = self.plans
        index = np.arange(len(p)) if index is None else index
        d = p.direction[index]
        along = p.along0[index] + d * p.speed[index] * (np.asarray(t) - p.t0[index])
        across = self.grid.line_position(p.axis[index], p.line[index]).astype(np.float64)
        offset = p.offset[index]
        along_u = p.axis[index] == AXIS_V
        u = np.where(along_u, along, across + d * offset)
        v = np.where(along_u, across - d * offset, along)
        yaw = np.where(along_u, np.where(d > 0, 0.0, np.pi), np.where(d > 0, np.pi / 2, -np.pi / 2))
        return u, v, yaw

    def world_positions(self, t: np.ndarray, index: np.ndarray | None = None):
        """World x, y, ground z and heading of agents at times t."""
        p = self.plans
        index = np.arange(len(p)) if index is None else index
        u, v, yaw = self.grid_positions(t, index)
        x, y = self.grid.to_world(u, v)
        z = self.terrain.height(x, y)
        if np.any(p.on_sidewalk[index]):  # on the slab where a block is, at road level when crossing a road
            i, j = self.grid.cell_index(AXIS_U, u), self.grid.cell_index(AXIS_V, v)
            u0, u1, v0, v1 = block_rect(self.grid, i, j)
            on_slab = p.on_sidewalk[index] & (u > u0) & (u < u1) & (v > v0) & (v < v1)
            z = z + np.where(on_slab, block_curb_height(self.grid, i, j), 0.0)
        return x, y, z, self.grid.world_yaw(u, v, yaw)

    def near(self, t: float, x: float, y: float, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Agents within `radius` of (x, y) at time t, with their x, y then."""
        if len(self.plans) == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0)
        u, v, _ = self.grid_positions(np.full(len(self.plans), t))
        ax, ay = self.grid.to_world(u, v)
        index = np.flatnonzero(np.hypot(ax - x, ay - y) < radius)
        return index, ax[index], ay[index]

    def meshes(self, index: np.ndarray, t: np.ndarray, positions=None) -> MeshPart:
        """Meshes of agents `index`, each at its own time t (labels moving-*, instance = index + 1);
        `positions` are their `world_positions` at those times if already known."""
        if len(index) == 0:
            return MeshPart.empty()
        p = self.plans
        x, y, z, yaw = self.world_positions(t, index) if positions is None else positions
        centre = np.stack([x, y], 1)
        instance = (index + 1).astype(np.uint16)
        kind = p.kind[index]
        parts = []
        for k, build in ((CAR, "car"), (TRUCK, "truck"), (CYCLIST, "cyclist"), (PEDESTRIAN, "pedestrian")):
            m = kind == k
            if not m.any():
                continue
            c, zz, w, inst = centre[m], z[m], yaw[m], instance[m]
            sel = index[m]
            if build == "car":
                parts.append(
                    car_meshes(
                        c,
                        zz,
                        w,
                        p.length[sel],
                        p.width[sel],
                        p.height[sel],
                        p.albedo[sel],
                        label=Label.MOVING_CAR,
                        instance=inst,
                    )
                )
            elif build == "truck":
                parts.append(truck_meshes(c, zz, w, p.length[sel], p.albedo[sel], instance=inst))
            elif build == "cyclist":
                parts.append(cyclist_meshes(c, zz, w, p.albedo[sel], instance=inst))
            else:
                travelled = p.speed[sel] * (t[m] - p.t0[sel])
                parts.append(
                    pedestrian_meshes(c, zz, w, p.height[sel], p.albedo[sel], travelled / 0.7 * np.pi, instance=inst)
                )
        return MeshPart.concatenate(parts)

    def extents(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounding radius and height of agents."""
        p = self.plans
        return 0.5 * np.hypot(p.length[index], p.width[index]) + 0.3, p.height[index] + 0.3
