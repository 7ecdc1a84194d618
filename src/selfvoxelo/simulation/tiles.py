"""The static world, generated lazily in square tiles along the route, with bounded memory.

A tile is a square of grid coordinates (`TILE_SIZE`). Its mesh holds the ground patch (with
country embankments), the raised slabs and curbs of the blocks it overlaps, every object of those
blocks anchored inside it, and the parts of strips (walls, rails, barriers) that cross it. Tiles
depend only on (seed, sequence, tile), never on the order they are built in.

`TiledWorld` keeps one Embree scene of every tile within reach of the sensor plus a margin, and
rebuilds it only when the car has moved `HYSTERESIS` metres since the last build (every few
seconds of driving, never per frame). Tiles that fall out of reach are dropped, so however long
the sequence, memory holds a disc of ~200 m of town.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from .block_layout import (PROFILE_NAMES, SINK, STRIP_PROFILES, BlockLayout, build_block, ground_offset)
from .materials import Material
from .primitives import MeshPart, blobs, boxes, cylinders, height_field, sphere_vertex_count, strip
from .random_streams import Stream, hash_uniform
from .ray_caster import RayScene
from .road_grid import AXIS_U, AXIS_V, RoadGrid
from .road_users import car_meshes
from .terrain import Terrain

TILE_SIZE = 64.0
GROUND_STEP = 8.0  # metres between ground vertices (the terrain bends over hundreds of metres)
STRIP_STEP = 4.0
OBJECT_REACH = 25.0  # the farthest an object reaches beyond its anchor (long buildings)
WARP_SLACK = 1.15  # grid distances may differ from world distances by the warp's stretch
HYSTERESIS = 35.0  # metres the car drives before the scene is rebuilt
BLOCK_CACHE = 64


class TileBuilder:
    def __init__(self, grid: RoadGrid, terrain: Terrain):
        self.grid, self.terrain = grid, terrain
        self._blocks: OrderedDict[tuple[int, int], BlockLayout] = OrderedDict()

    def block(self, i: int, j: int) -> BlockLayout:
        key = (i, j)
        if key in self._blocks:
            self._blocks.move_to_end(key)
            return self._blocks[key]
        layout = build_block(self.grid, i, j)
        self._blocks[key] = layout
        if len(self._blocks) > BLOCK_CACHE:
            self._blocks.popitem(last=False)
        return layout

    def _ground_z(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, y = self.grid.to_world(u, v)
        return x, y, self.terrain.height(x, y) + ground_offset(self.grid, u, v)

    def _patch(self, u0, u1, v0, v1, lift: float, material) -> MeshPart:
        nu = max(int(np.ceil((u1 - u0) / GROUND_STEP)), 1) + 1
        nv = max(int(np.ceil((v1 - v0) / GROUND_STEP)), 1) + 1
        u, v = np.meshgrid(np.linspace(u0, u1, nu), np.linspace(v0, v1, nv), indexing="ij")
        x, y, z = self._ground_z(u, v)
        return height_field(x, y, z + lift, material, 0.2, grid_uv=(u, v))

    def tile(self, ti: int, tj: int) -> MeshPart:
        grid = self.grid
        u0, v0 = ti * TILE_SIZE, tj * TILE_SIZE
        u1, v1 = u0 + TILE_SIZE, v0 + TILE_SIZE
        parts = [self._patch(u0, u1, v0, v1, 0.0, Material.GROUND)]
        i_range = range(int(grid.cell_index(AXIS_U, u0)), int(grid.cell_index(AXIS_U, u1)) + 1)
        j_range = range(int(grid.cell_index(AXIS_V, v0)), int(grid.cell_index(AXIS_V, v1)) + 1)
        for i in i_range:
            for j in j_range:
                layout = self.block(i, j)
                bu0, bu1, bv0, bv1 = layout.rect
                if layout.style.curbs:
                    cu0, cu1, cv0, cv1 = max(bu0, u0), min(bu1, u1), max(bv0, v0), min(bv1, v1)
                    if cu1 > cu0 and cv1 > cv0:
                        parts.append(self._patch(cu0, cu1, cv0, cv1, layout.curb_height, Material.SLAB))
                parts += self._objects(layout, (u0, u1, v0, v1))
        return MeshPart.concatenate(parts)

    def _anchored(self, columns: dict, square) -> dict:
        if not columns:
            return {}
        u0, u1, v0, v1 = square
        inside = (columns["u"] >= u0) & (columns["u"] < u1) & (columns["v"] >= v0) & (columns["v"] < v1)
        if not inside.any():
            return {}
        return {k: a[inside] for k, a in columns.items()}

    def _anchor(self, c: dict):
        x, y, z = self._ground_z(c["u"], c["v"])
        return np.stack([x, y], 1), z + c["z"]

    def _objects(self, layout: BlockLayout, square) -> list[MeshPart]:
        grid, parts = self.grid, []
        c = self._anchored(layout.boxes, square)
        if c:
            centre, z = self._anchor(c)
            yaw = grid.world_yaw(c["u"], c["v"], c["yaw"])
            parts.append(boxes(centre, z, np.stack([c["length"], c["width"], c["height"]], 1), yaw, c["material"],
                               c["albedo"], top_scale=np.stack([c["top_x"], c["top_y"]], 1),
                               floor_height=c["floor_height"], bay_width=c["bay"], window_base=z + SINK))
        c = self._anchored(layout.cylinders, square)
        if c:
            centre, z = self._anchor(c)
            parts.append(cylinders(centre, z, c["radius"], c["height"], c["material"], c["albedo"],
                                   top_radius=c["top_radius"]))
        c = self._anchored(layout.blobs, square)
        if c:
            for detail in np.unique(c["detail"]):
                pick = c["detail"] == detail
                d = {k: a[pick] for k, a in c.items()}
                centre, z = self._anchor(d)
                count = sphere_vertex_count(int(detail))
                noise = hash_uniform(grid.seed, grid.sequence, Stream.BLOCK, 3, layout.i, layout.j,
                                     d["ident"][:, None], np.arange(count)[None, :])
                parts.append(blobs(centre, z, np.stack([d["rx"], d["ry"], d["rz"]], 1),
                                   d["roughness"][:, None] * (2.0 * noise - 1.0) * 1.2, d["material"], d["albedo"],
                                   subdivisions=int(detail)))
        c = self._anchored(layout.cars, square)
        if c:
            centre, z = self._anchor(c)
            parts.append(car_meshes(centre, z, grid.world_yaw(c["u"], c["v"], c["yaw"]), c["length"], c["width"],
                                    c["height"], c["albedo"]))
        parts += self._strips(layout, square)
        return parts

    def _strips(self, layout: BlockLayout, square) -> list[MeshPart]:
        s = layout.strips
        if not s:
            return []
        u0, u1, v0, v1 = square
        lo = np.where(s["axis"] == 0, u0, v0)
        hi = np.where(s["axis"] == 0, u1, v1)
        cross_lo = np.where(s["axis"] == 0, v0, u0)
        cross_hi = np.where(s["axis"] == 0, v1, u1)
        start, end = np.maximum(s["start"], lo), np.minimum(s["end"], hi)
        keep = np.flatnonzero((end > start) & (s["cross"] >= cross_lo) & (s["cross"] < cross_hi))
        parts = []
        for k in keep:  # a handful of strips per tile
            n = max(int(np.ceil((end[k] - start[k]) / STRIP_STEP)), 1) + 1
            along = np.linspace(start[k], end[k], n)
            cross = np.full(n, s["cross"][k])
            u, v = (along, cross) if s["axis"][k] == 0 else (cross, along)
            x, y, z = self._ground_z(u, v)
            J = self.grid.jacobian(u, v)
            normal_grid = np.array([0.0, 1.0]) if s["axis"][k] == 0 else np.array([-1.0, 0.0])
            normal = J @ normal_grid
            normal /= np.linalg.norm(normal, axis=1, keepdims=True)
            shape, closed = STRIP_PROFILES[PROFILE_NAMES[s["profile"][k]]]
            profile = shape * np.array([s["thickness"][k], s["height"][k]])
            parts.append(strip(np.stack([x, y], 1), z + s["z"][k], normal, profile, closed, int(s["material"][k]),
                               s["albedo"][k]))
        return parts


class TiledWorld:
    """The Embree scene of the static world around the sensor, rebuilt as the car moves on."""

    def __init__(self, grid: RoadGrid, terrain: Terrain, view_range: float):
        self.grid, self.builder = grid, TileBuilder(grid, terrain)
        self.reach = (view_range + OBJECT_REACH) * WARP_SLACK + HYSTERESIS
        self.tiles: dict[tuple[int, int], MeshPart] = {}
        self.scene: RayScene | None = None
        self.centre: np.ndarray | None = None
        self.rebuilds = 0
        self.tiles_built = 0

    def needed_tiles(self, u: float, v: float) -> list[tuple[int, int]]:
        r = self.reach
        keys = []
        for ti in range(int(np.floor((u - r) / TILE_SIZE)), int(np.floor((u + r) / TILE_SIZE)) + 1):
            for tj in range(int(np.floor((v - r) / TILE_SIZE)), int(np.floor((v + r) / TILE_SIZE)) + 1):
                du = max(ti * TILE_SIZE - u, 0.0, u - (ti + 1) * TILE_SIZE)
                dv = max(tj * TILE_SIZE - v, 0.0, v - (tj + 1) * TILE_SIZE)
                if du * du + dv * dv <= r * r:
                    keys.append((ti, tj))
        return keys

    def scene_at(self, x: float, y: float) -> RayScene:
        u, v = (float(a) for a in self.grid.to_grid(x, y))
        here = np.array([u, v])
        if self.scene is not None and np.linalg.norm(here - self.centre) <= HYSTERESIS:
            return self.scene
        keys = self.needed_tiles(u, v)
        for key in keys:
            if key not in self.tiles:
                self.tiles[key] = self.builder.tile(*key)
                self.tiles_built += 1
        wanted = set(keys)
        for key in [k for k in self.tiles if k not in wanted]:
            del self.tiles[key]  # out of reach: memory stays bounded
        self.scene = RayScene(MeshPart.concatenate([self.tiles[k] for k in sorted(keys)]))
        self.centre = here
        self.rebuilds += 1
        return self.scene
