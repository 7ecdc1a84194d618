"""The static world, generated lazily in square tiles along the route, with bounded memory.

A tile is a square of grid coordinates (`TILE_SIZE`). Its mesh holds the ground of the blocks it
overlaps, cut to the square: asphalt strips, lane markings, raised sidewalks with curbs and paved
or green block interiors in towns, grass with embankments in the country; every object of those
blocks anchored inside it, and the parts of strips (walls, rails, barriers) that cross it. The
ground is made of separate patches per surface, so every face has its final material. Tiles
depend only on (seed, sequence, tile), never on the order they are built in.

`TiledWorld` builds Embree scenes of every tile within reach of a centre (the sensor's range,
plus how far objects reach beyond their anchors, plus `HYSTERESIS`); a new centre is taken when
the car has moved `HYSTERESIS` metres from the last one (every few seconds of driving, never per
frame). Tiles that fall out of reach of the latest scenes are dropped, so however long the
sequence, memory holds a disc of ~180 m radius of town.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from .block_layout import PROFILE_NAMES, SINK, STRIP_PROFILES, BlockLayout, build_block, ground_offset
from .materials import LABEL, Material, albedo
from .primitives import WINDOW_FIELDS, MeshPart, blobs, boxes, cylinders, height_field, sphere_vertex_count, strip
from .random_streams import Stream, hash_uniform
from .ray_caster import RayScene
from .road_grid import AXIS_U, AXIS_V, RoadGrid
from .road_users import car_meshes
from .terrain import Terrain

TILE_SIZE = 64.0
GROUND_STEP = 8.0  # metres between ground vertices (the terrain bends over hundreds of metres)
STRIP_STEP = 4.0
MARKING_LIFT = 0.02  # paint lies just above the asphalt (above its chords between vertices too)
OBJECT_REACH = 25.0  # the farthest an object reaches beyond its anchor (long buildings)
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

    def _patch(self, rect, square, lift: float, material: Material, embankment: bool = False) -> MeshPart:
        """A ground patch over rect ∩ square (grid coordinates), following the terrain, each face
        with its own albedo (a patchwork of asphalt, paving or grass)."""
        u0, u1 = max(rect[0], square[0]), min(rect[1], square[1])
        v0, v1 = max(rect[2], square[2]), min(rect[3], square[3])
        if u1 - u0 < 0.01 or v1 - v0 < 0.01:
            return MeshPart.empty()
        nu = max(int(np.ceil((u1 - u0) / GROUND_STEP)), 1) + 1
        nv = max(int(np.ceil((v1 - v0) / GROUND_STEP)), 1) + 1
        u, v = np.meshgrid(np.linspace(u0, u1, nu), np.linspace(v0, v1, nv), indexing="ij")
        x, y = self.grid.to_world(u, v)
        z = self.terrain.height(x, y) + (ground_offset(self.grid, u, v) if embankment else 0.0) + lift
        part = height_field(x, y, z, material, 0.0)
        centre_u = np.tile(0.5 * (u[:-1, :-1] + u[1:, 1:]).ravel(), 2)  # both triangles of each quad
        centre_v = np.tile(0.5 * (v[:-1, :-1] + v[1:, 1:]).ravel(), 2)
        shade = hash_uniform(
            self.grid.seed,
            self.grid.sequence,
            Stream.BLOCK,
            4,
            int(material),
            np.floor(centre_u / 2.0),
            np.floor(centre_v / 2.0),
        )
        part.albedo[:] = albedo(material, shade)
        return part

    def _ground(self, layout: BlockLayout, square) -> list[MeshPart]:
        """Asphalt around the block (the cell minus its rectangle, as four strips); inside it the
        raised sidewalks and the paved or green interior of a town block, or the country's grass."""
        cu0, cu1, cv0, cv1 = layout.cell
        u0, u1, v0, v1 = layout.rect
        road = [(cu0, cu1, cv0, v0), (cu0, cu1, v1, cv1), (cu0, u0, v0, v1), (u1, cu1, v0, v1)]
        parts = [self._patch(r, square, 0.0, Material.ASPHALT) for r in road]
        if not layout.style.curbs:
            return parts + [self._patch(layout.rect, square, 0.0, Material.GRASS, embankment=True)]
        s, e, n, w = layout.sidewalks
        walks = [(u0, u1, v0, v0 + s), (u0, u1, v1 - n, v1), (u0, u0 + w, v0 + s, v1 - n), (u1 - e, u1, v0 + s, v1 - n)]
        inner = Material.PAVING if layout.style.buildings == "facades" else Material.GRASS
        parts += [self._patch(r, square, layout.curb_height, Material.PAVING) for r in walks]
        return parts + [self._patch((u0 + w, u1 - e, v0 + s, v1 - n), square, layout.curb_height, inner)]

    def tile(self, ti: int, tj: int) -> MeshPart:
        grid = self.grid
        u0, v0 = ti * TILE_SIZE, tj * TILE_SIZE
        square = (u0, u0 + TILE_SIZE, v0, v0 + TILE_SIZE)
        parts = []
        for i in range(int(grid.cell_index(AXIS_U, square[0])), int(grid.cell_index(AXIS_U, square[1])) + 1):
            for j in range(int(grid.cell_index(AXIS_V, square[2])), int(grid.cell_index(AXIS_V, square[3])) + 1):
                layout = self.block(i, j)
                parts += self._ground(layout, square)
                parts += self._objects(layout, square)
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
            parts.append(
                boxes(
                    centre,
                    z,
                    np.stack([c["length"], c["width"], c["height"]], 1),
                    yaw,
                    c["material"],
                    c["albedo"],
                    top_scale=np.stack([c["top_x"], c["top_y"]], 1),
                    floor_height=c["floor_height"],
                    bay_width=c["bay"],
                    window_base=z + SINK,
                )
            )
        c = self._anchored(layout.cylinders, square)
        if c:
            centre, z = self._anchor(c)
            parts.append(
                cylinders(centre, z, c["radius"], c["height"], c["material"], c["albedo"], top_radius=c["top_radius"])
            )
        c = self._anchored(layout.blobs, square)
        if c:
            for detail in np.unique(c["detail"]):
                pick = c["detail"] == detail
                d = {k: a[pick] for k, a in c.items()}
                centre, z = self._anchor(d)
                count = sphere_vertex_count(int(detail))
                noise = hash_uniform(
                    grid.seed,
                    grid.sequence,
                    Stream.BLOCK,
                    3,
                    layout.i,
                    layout.j,
                    d["ident"][:, None],
                    np.arange(count)[None, :],
                )
                parts.append(
                    blobs(
                        centre,
                        z,
                        np.stack([d["rx"], d["ry"], d["rz"]], 1),
                        d["roughness"][:, None] * (2.0 * noise - 1.0) * 1.2,
                        d["material"],
                        d["albedo"],
                        subdivisions=int(detail),
                    )
                )
        c = self._anchored(layout.cars, square)
        if c:
            centre, z = self._anchor(c)
            parts.append(
                car_meshes(
                    centre,
                    z,
                    grid.world_yaw(c["u"], c["v"], c["yaw"]),
                    c["length"],
                    c["width"],
                    c["height"],
                    c["albedo"],
                )
            )
        parts += self._strips(layout, square)
        parts.append(self._markings(layout, square))
        return parts

    def _markings(self, layout: BlockLayout, square) -> MeshPart:
        """Painted lines as flat ribbons just above the asphalt, cut into pieces of at most
        GROUND_STEP so they follow the terrain and the bends."""
        m = layout.markings
        if not m:
            return MeshPart.empty()
        u0, u1, v0, v1 = square
        along_u = m["axis"] == 0
        start = np.maximum(m["start"], np.where(along_u, u0, v0))
        end = np.minimum(m["end"], np.where(along_u, u1, v1))
        inside = (end > start) & (m["cross"] >= np.where(along_u, v0, u0)) & (m["cross"] < np.where(along_u, v1, u1))
        if not inside.any():
            return MeshPart.empty()
        start, end, cross, width, along_u = (
            start[inside],
            end[inside],
            m["cross"][inside],
            m["width"][inside],
            along_u[inside],
        )
        pieces = np.maximum(np.ceil((end - start) / GROUND_STEP).astype(np.int64), 1)
        owner = np.repeat(np.arange(len(start)), pieces)
        k = np.arange(len(owner)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
        step = (end - start) / pieces
        a0 = start[owner] + k * step[owner]
        a1 = a0 + step[owner]
        half = 0.5 * width[owner]
        along = np.stack([a0, a1, a1, a0], 1)
        across = cross[owner][:, None] + np.stack([-half, -half, half, half], 1)
        flip = along_u[owner][:, None]
        u, v = np.where(flip, along, across), np.where(flip, across, along)
        x, y = self.grid.to_world(u, v)
        z = self.terrain.height(x, y) + MARKING_LIFT
        vertices = np.stack([x, y, z], -1).reshape(-1, 3)
        faces = (np.array([[0, 1, 2], [0, 2, 3]])[None] + 4 * np.arange(len(owner))[:, None, None]).reshape(-1, 3)
        shade = hash_uniform(
            self.grid.seed, self.grid.sequence, Stream.BLOCK, 5, layout.i, layout.j, np.arange(len(owner))
        )
        return MeshPart(
            vertices,
            faces,
            np.full(len(faces), Material.MARKING, np.uint8),
            np.repeat(albedo(Material.MARKING, shade), 2),
            np.full(len(faces), LABEL[Material.MARKING], np.uint16),
            np.zeros(len(faces), np.uint16),
            np.zeros((len(faces), WINDOW_FIELDS), np.float32),
        )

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
            parts.append(
                strip(
                    np.stack([x, y], 1), z + s["z"][k], normal, profile, closed, int(s["material"][k]), s["albedo"][k]
                )
            )
        return parts


class TiledWorld:
    """Embree scenes of the static world, each holding every tile within `reach` of its centre, so
    a sensor within HYSTERESIS of the centre sees all it could see."""

    def __init__(self, grid: RoadGrid, terrain: Terrain, view_range: float, keep_scenes: int = 2):
        self.grid, self.builder = grid, TileBuilder(grid, terrain)
        self.reach = view_range + OBJECT_REACH + HYSTERESIS  # world metres
        self.keep_scenes = keep_scenes  # sweeps rendered in parallel may straddle a rebuild
        self.tiles: dict[tuple[int, int], MeshPart] = {}
        self.scenes: OrderedDict[tuple[float, float], tuple[RayScene, list]] = OrderedDict()
        self.scene: RayScene | None = None  # the latest scene handed out
        self.rebuilds = 0
        self.tiles_built = 0

    def needed_tiles(self, x: float, y: float) -> list[tuple[int, int]]:
        """Tiles whose warped square (its bounding box in the world) comes within `reach` of (x, y)."""
        u, v = (float(a) for a in self.grid.to_grid(x, y))
        r = self.reach / (1.0 - self.grid.max_shear) + TILE_SIZE  # in grid metres, generously
        ti = np.arange(int(np.floor((u - r) / TILE_SIZE)), int(np.floor((u + r) / TILE_SIZE)) + 1)
        tj = np.arange(int(np.floor((v - r) / TILE_SIZE)), int(np.floor((v + r) / TILE_SIZE)) + 1)
        ti, tj = (a.ravel() for a in np.meshgrid(ti, tj, indexing="ij"))
        steps = np.array([0.0, 0.5, 1.0])  # corners and edge midpoints: the bends bulge the edges a little
        su, sv = (a.ravel() for a in np.meshgrid(steps, steps, indexing="ij"))
        wx, wy = self.grid.to_world((ti[:, None] + su) * TILE_SIZE, (tj[:, None] + sv) * TILE_SIZE)
        dx = np.maximum(np.maximum(wx.min(1) - x, x - wx.max(1)), 0.0)
        dy = np.maximum(np.maximum(wy.min(1) - y, y - wy.max(1)), 0.0)
        near = np.hypot(dx, dy) <= self.reach + 2.0
        return [(int(a), int(b)) for a, b in zip(ti[near], tj[near])]

    def scene_around(self, x: float, y: float) -> RayScene:
        """The scene centred on (x, y), built once and kept while it is among the latest few."""
        key = (float(x), float(y))
        if key not in self.scenes:
            keys = self.needed_tiles(x, y)
            for tile in keys:
                if tile not in self.tiles:
                    self.tiles[tile] = self.builder.tile(*tile)
                    self.tiles_built += 1
            self.scenes[key] = (RayScene(MeshPart.concatenate([self.tiles[k] for k in sorted(keys)])), keys)
            self.rebuilds += 1
            while len(self.scenes) > self.keep_scenes:
                self.scenes.popitem(last=False)
            wanted = {tile for _, tiles in self.scenes.values() for tile in tiles}
            for tile in [k for k in self.tiles if k not in wanted]:
                del self.tiles[tile]  # out of reach: memory stays bounded
        self.scenes.move_to_end(key)
        self.scene = self.scenes[key][0]
        return self.scene


def scene_centres(positions: np.ndarray) -> np.ndarray:
    """For each sweep the index of the sweep whose position centres its scene: a new centre each
    time the car gets HYSTERESIS metres from the last, decided in sweep order, so the scene used for
    a sweep does not depend on which sweeps were rendered before it or alongside it."""
    centres = np.empty(len(positions), dtype=np.int64)
    current = 0
    for k, p in enumerate(positions):
        if np.hypot(*(p - positions[current])) > HYSTERESIS:
            current = k
        centres[k] = current
    return centres
