"""What stands in one block of the grid: parameters of every object, in grid coordinates.

A block is the cell between four grid lines. Town blocks have a raised slab (curbs, sidewalks)
and along each side: street trees, lamps, signs near corners, parked cars in the parking lane,
and facades (urban: rows of buildings with windows, balconies; suburban: detached houses with
ridge roofs, yard fences, walls or hedges, yard trees and bushes). Country blocks have no curbs:
an embankment or ditch beside the road, guard rails, scattered trees and bushes, hedgerows,
utility poles. Highway lines carry a median barrier. Nothing here is a mesh yet: the tile
builder turns the objects anchored in a tile into triangles. A block is generated from its own
random stream, so it is the same whenever and from wherever it is first needed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .materials import Material, albedo
from .profiles import DistrictStyle
from .random_streams import Stream, generator, hash_uniform
from .road_grid import AXIS_U, AXIS_V, CrossSection, RoadGrid

# 2D cross-sections swept by strips: (lateral, height) in units of the strip's thickness and height
STRIP_PROFILES = {
    "curb": (np.array([[0.0, -0.3], [0.0, 1.0]]), False),
    "wall": (np.array([[-0.5, 0.0], [0.5, 0.0], [0.5, 1.0], [-0.5, 1.0]]), True),
    "barrier": (np.array([[-0.5, 0.0], [0.5, 0.0], [0.3, 0.35], [0.15, 1.0], [-0.15, 1.0], [-0.3, 0.35]]), True),
}
PROFILE_NAMES = tuple(STRIP_PROFILES)
EMBANKMENT_RAMP = (1.5, 9.0)  # metres inside the road edge where the side slope starts, and its width
SINK = 1.0  # metres buildings reach below their ground point, so slopes never show a gap
DASH = (3.0, 9.0)  # town lane lines: 3 m of paint every 9 m
HIGHWAY_DASH = (6.0, 18.0)


class Columns:
    """Rows of object parameters collected one by one, handed out as arrays."""

    def __init__(self):
        self.rows: list[dict] = []

    def add(self, **row) -> None:
        self.rows.append(row)

    def arrays(self) -> dict[str, np.ndarray]:
        if not self.rows:
            return {}
        return {key: np.array([r[key] for r in self.rows]) for key in self.rows[0]}


@dataclass
class Side:
    """One side of a block's rectangle, walked with the block on the left (counter-clockwise)."""

    origin: np.ndarray  # grid point of the side's first corner
    direction: np.ndarray  # unit grid vector along the side
    inward: np.ndarray  # unit grid vector into the block
    length: float
    section: CrossSection  # of the road along this side
    axis: int  # of that road's grid line
    line: int

    def point(self, a, n) -> np.ndarray:
        a, n = np.asarray(a, dtype=np.float64), np.asarray(n, dtype=np.float64)
        return self.origin + a[..., None] * self.direction + n[..., None] * self.inward

    @property
    def yaw(self) -> float:
        return float(np.arctan2(self.direction[1], self.direction[0]))


@dataclass
class BlockLayout:
    i: int
    j: int
    style: DistrictStyle
    cell: tuple[float, float, float, float]  # u0, u1, v0, v1 of the grid cell (road centre lines)
    rect: tuple[float, float, float, float]  # u0, u1, v0, v1 of the curb (or asphalt edge) rectangle
    curb_height: float
    sidewalks: tuple[float, float, float, float]  # widths along the sides S, E, N, W (towns)
    boxes: dict = field(default_factory=dict)
    cylinders: dict = field(default_factory=dict)
    blobs: dict = field(default_factory=dict)
    strips: dict = field(default_factory=dict)
    cars: dict = field(default_factory=dict)
    markings: dict = field(default_factory=dict)  # painted lines: axis, cross, start, end, width


def block_rect(grid: RoadGrid, i, j) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """u0, u1, v0, v1 of the raised (or unpaved) part of blocks (i, j), vectorised."""
    curbs = grid.has_curbs(i, j)
    u0 = grid.line_position(AXIS_U, i) + grid.section(AXIS_U, i).road_edge(curbs)
    u1 = grid.line_position(AXIS_U, np.asarray(i) + 1) - grid.section(AXIS_U, np.asarray(i) + 1).road_edge(curbs)
    v0 = grid.line_position(AXIS_V, j) + grid.section(AXIS_V, j).road_edge(curbs)
    v1 = grid.line_position(AXIS_V, np.asarray(j) + 1) - grid.section(AXIS_V, np.asarray(j) + 1).road_edge(curbs)
    return u0, u1, v0, v1


def block_curb_height(grid: RoadGrid, i, j) -> np.ndarray:
    return np.where(grid.has_curbs(i, j), grid.section(AXIS_V, j).curb_height, 0.0)


def _embankment_height(grid: RoadGrid, i, j, side) -> np.ndarray:
    """Height of the ground beside side `side` (0 S, 1 E, 2 N, 3 W) of country blocks."""
    lo = np.array([d.embankment[0] for d in grid.districts])[grid.district(i, j)]
    hi = np.array([d.embankment[1] for d in grid.districts])[grid.district(i, j)]
    u = hash_uniform(grid.seed, grid.sequence, Stream.BLOCK, 1, i, j, side)
    share = np.array([d.embankment_flat_share for d in grid.districts])[grid.district(i, j)]
    flat = hash_uniform(grid.seed, grid.sequence, Stream.BLOCK, 2, i, j, side) < share
    return np.where(flat, 0.0, lo + u * (hi - lo))


def ground_offset(grid: RoadGrid, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Height of the ground above the terrain at grid points: 0 on roads and in towns; in the
    country the embankment (or ditch) of the nearest block side, ramping up from the road edge."""
    u, v = np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64)
    i, j = grid.cell_index(AXIS_U, u), grid.cell_index(AXIS_V, v)
    country = ~grid.has_curbs(i, j)
    if not country.any():
        return np.zeros(u.shape)
    u0, u1, v0, v1 = block_rect(grid, i, j)
    inside = np.stack([v - v0, u1 - u, v1 - v, u - u0], axis=-1)  # distances to sides S, E, N, W
    nearest = np.argmin(inside, axis=-1)
    depth = np.take_along_axis(inside, nearest[..., None], -1)[..., 0]
    height = _embankment_height(grid, i, j, nearest)
    start, width = EMBANKMENT_RAMP
    ramp = np.clip((depth - start) / width, 0.0, 1.0)
    return np.where(country & (depth > 0), height * ramp * ramp * (3 - 2 * ramp), 0.0)


class _BlockBuilder:
    def __init__(self, grid: RoadGrid, i: int, j: int):
        self.grid, self.i, self.j = grid, i, j
        self.rng = generator(grid.seed, grid.sequence, Stream.BLOCK, i, j)
        self.style = grid.district_style(i, j)
        u0, u1, v0, v1 = (float(x) for x in block_rect(grid, i, j))
        self.rect = (u0, u1, v0, v1)
        self.curb_height = float(block_curb_height(grid, i, j))
        sec = lambda axis, k: grid.section(axis, k)  # noqa: E731
        self.sides = [
            Side(np.array([u0, v0]), np.array([1.0, 0.0]), np.array([0.0, 1.0]), u1 - u0, sec(AXIS_V, j), AXIS_V, j),
            Side(
                np.array([u1, v0]),
                np.array([0.0, 1.0]),
                np.array([-1.0, 0.0]),
                v1 - v0,
                sec(AXIS_U, i + 1),
                AXIS_U,
                i + 1,
            ),
            Side(
                np.array([u1, v1]),
                np.array([-1.0, 0.0]),
                np.array([0.0, -1.0]),
                u1 - u0,
                sec(AXIS_V, j + 1),
                AXIS_V,
                j + 1,
            ),
            Side(np.array([u0, v1]), np.array([0.0, -1.0]), np.array([1.0, 0.0]), v1 - v0, sec(AXIS_U, i), AXIS_U, i),
        ]
        self.boxes, self.cylinders, self.blobs, self.strips, self.cars = (
            Columns(),
            Columns(),
            Columns(),
            Columns(),
            Columns(),
        )
        self.markings = Columns()
        self.blob_count = 0

    # --- object helpers (grid coordinates; z above the local ground) ------------------------------
    def box(self, point, z, length, width, height, yaw, material, alb=None, top=(1.0, 1.0), floor_height=0.0, bay=0.0):
        alb = float(albedo(material, self.rng.random())) if alb is None else alb
        self.boxes.add(
            u=point[0],
            v=point[1],
            z=z,
            length=length,
            width=width,
            height=height,
            yaw=yaw,
            top_x=top[0],
            top_y=top[1],
            material=int(material),
            albedo=alb,
            floor_height=floor_height,
            bay=bay,
        )

    def cylinder(self, point, z, radius, height, material, top_radius=None):
        self.cylinders.add(
            u=point[0],
            v=point[1],
            z=z,
            radius=radius,
            height=height,
            top_radius=radius if top_radius is None else top_radius,
            material=int(material),
            albedo=float(albedo(material, self.rng.random())),
        )

    def blob(self, point, z, rx, ry, rz, roughness, material, detail=1):
        self.blobs.add(
            u=point[0],
            v=point[1],
            z=z,
            rx=rx,
            ry=ry,
            rz=rz,
            roughness=roughness,
            material=int(material),
            albedo=float(albedo(material, self.rng.random())),
            ident=self.blob_count,
            detail=detail,
        )
        self.blob_count += 1

    def strip(self, side: Side, a0, a1, n, z, thickness, height, profile, material):
        """A straight strip along `side` from a0 to a1 at inward distance n."""
        if a1 - a0 < 0.2:
            return
        p0, p1 = side.point(a0, n), side.point(a1, n)
        axis = 0 if abs(side.direction[0]) > 0.5 else 1  # runs along u (0) or v (1)
        self.strips.add(
            axis=axis,
            cross=float(p0[1 - axis]),
            start=float(min(p0[axis], p1[axis])),
            end=float(max(p0[axis], p1[axis])),
            z=z,
            thickness=thickness,
            height=height,
            profile=PROFILE_NAMES.index(profile),
            material=int(material),
            albedo=float(albedo(material, self.rng.random())),
        )

    def tree(self, point, z, scale=1.0):
        rng = self.rng
        trunk_h = rng.uniform(1.8, 3.5) * scale
        radius = rng.uniform(1.6, 3.2) * scale
        self.cylinder(
            point,
            z - 0.3,
            rng.uniform(0.1, 0.22) * scale,
            trunk_h + 0.3 + 0.5 * radius,
            Material.TRUNK,
            top_radius=rng.uniform(0.05, 0.1),
        )
        squash = rng.uniform(0.7, 1.3)
        self.blob(
            point + rng.normal(0, 0.2, 2),
            z + trunk_h + radius * squash * 0.8,
            radius * rng.uniform(0.85, 1.15),
            radius * rng.uniform(0.85, 1.15),
            radius * squash,
            0.25,
            Material.FOLIAGE,
            detail=1,
        )

    def bush(self, point, z):
        r = self.rng.uniform(0.4, 1.3)
        self.blob(
            point,
            z + 0.5 * r,
            r * self.rng.uniform(0.8, 1.6),
            r * self.rng.uniform(0.8, 1.6),
            r * 0.7,
            0.25,
            Material.FOLIAGE,
            detail=1,
        )

    def car(self, point, z, yaw, length=None):
        rng = self.rng
        self.cars.add(
            u=point[0],
            v=point[1],
            z=z,
            yaw=yaw,
            length=rng.uniform(4.0, 4.9) if length is None else length,
            width=rng.uniform(1.72, 1.9),
            height=rng.uniform(1.4, 1.6),
            albedo=float(albedo(Material.CAR_PAINT, rng.random())),
        )

    # --- the block ---------------------------------------------------------------------------
    def build(self) -> BlockLayout:
        style = self.style
        for k, side in enumerate(self.sides):
            if style.curbs:
                self.curb(side)
                self.street_furniture(side, k)
                self.parked_cars(side)
                if style.buildings == "facades":
                    self.facades(side, k)
                elif style.buildings == "houses":
                    self.houses(side, k)
            else:
                self.country_side(side, k)
        if style.curbs and style.yard_trees > 0:
            self.backyards()
        self.median_barriers()
        self.road_markings()
        cell = (
            float(self.grid.line_position(AXIS_U, self.i)),
            float(self.grid.line_position(AXIS_U, self.i + 1)),
            float(self.grid.line_position(AXIS_V, self.j)),
            float(self.grid.line_position(AXIS_V, self.j + 1)),
        )
        return BlockLayout(
            self.i,
            self.j,
            style,
            cell,
            self.rect,
            self.curb_height,
            tuple(float(side.section.sidewalk) for side in self.sides),
            self.boxes.arrays(),
            self.cylinders.arrays(),
            self.blobs.arrays(),
            self.strips.arrays(),
            self.cars.arrays(),
            self.markings.arrays(),
        )

    def curb(self, side: Side) -> None:
        self.strip(side, 0.0, side.length, 0.0, 0.0, 1.0, self.curb_height, "curb", Material.CURB)

    def street_furniture(self, side: Side, k: int) -> None:
        rng, style, z = self.rng, self.style, self.curb_height
        if rng.random() < style.street_tree_probability:
            a = rng.uniform(4.0, 10.0)
            while a < side.length - 4.0:
                self.tree(side.point(a, rng.uniform(0.7, 1.1)), z)
                a += rng.uniform(*style.street_tree_spacing)
        if style.lamp_spacing[1] > 0:
            a = rng.uniform(3.0, style.lamp_spacing[0])
            while a < side.length - 3.0:
                self.lamp(side, a, 0.45, z)
                a += rng.uniform(*style.lamp_spacing)
        if rng.random() < style.sign_probability:
            self.sign(side, rng.uniform(2.5, 5.0), 0.4, z)
        if rng.random() < 0.3:  # bollards or a bin here and there
            for a in rng.uniform(5.0, max(side.length - 5.0, 6.0), rng.integers(1, 4)):
                self.cylinder(side.point(a, 0.3), z, 0.1, 0.9, Material.POLE)

    def lamp(self, side: Side, a: float, n: float, z: float) -> None:
        height = self.rng.uniform(6.0, 8.0)
        base = side.point(a, n)
        self.cylinder(base, z, 0.09, height, Material.POLE, top_radius=0.06)
        arm = side.point(a, n - 0.8)
        self.box(arm, z + height - 0.1, 0.15, 1.8, 0.12, side.yaw, Material.POLE)
        self.box(side.point(a, n - 1.6), z + height - 0.35, 0.5, 0.3, 0.25, side.yaw, Material.POLE)

    def sign(self, side: Side, a: float, n: float, z: float) -> None:
        base = side.point(a, n)
        self.cylinder(base, z, 0.035, 2.6, Material.POLE)
        self.box(base, z + 2.0, 0.05, 0.65, 0.65, side.yaw, Material.SIGN)

    def parked_cars(self, side: Side) -> None:
        rng, section = self.rng, side.section
        if not bool(section.parking) or self.style.parked_car_occupancy <= 0:
            return
        n = -0.5 * float(section.parking_width) - 0.05
        a = rng.uniform(7.0, 12.0)
        while a < side.length - 12.0:
            length = rng.uniform(5.0, 5.6) if rng.random() < 0.1 else rng.uniform(4.0, 4.9)
            if rng.random() < self.style.parked_car_occupancy:
                yaw = side.yaw + (np.pi if rng.random() < 0.15 else 0.0) + rng.normal(0, 0.02)
                self.car(side.point(a + length / 2, n + rng.normal(0, 0.1)), 0.0, yaw, length)
            a += length + rng.uniform(0.6, 2.5)

    def facades(self, side: Side, k: int) -> None:
        rng, style, z = self.rng, self.style, self.curb_height
        walk = float(side.section.sidewalk)
        margin = style.building_depth[1] + style.setback[1] + walk if k in (1, 3) else 0.0
        a = margin + rng.uniform(0.0, 3.0)
        end = side.length - margin
        while a < end - style.building_width[0]:
            width = min(rng.uniform(*style.building_width), end - a)
            setback = rng.uniform(*style.setback)
            depth = rng.uniform(*style.building_depth)
            floors = int(rng.integers(int(style.floors[0]), int(style.floors[1]) + 1))
            height = floors * style.floor_height + rng.uniform(0.3, 1.2)
            front = walk + setback
            centre = side.point(a + width / 2, front + depth / 2)
            self.box(
                centre,
                z - SINK,
                width,
                depth,
                height + SINK,
                side.yaw,
                Material.FACADE,
                floor_height=style.floor_height,
                bay=rng.uniform(1.8, 3.2),
            )
            if rng.random() < 0.35:  # a roof structure
                self.box(
                    side.point(a + rng.uniform(0.3, 0.7) * width, front + rng.uniform(0.3, 0.7) * depth),
                    z + height,
                    rng.uniform(2, 5),
                    rng.uniform(2, 4),
                    rng.uniform(1.5, 3.0),
                    side.yaw,
                    Material.ROOF,
                )
            if rng.random() < style.facade_detail_probability and floors > 1:
                for b in np.arange(rng.uniform(1.0, 3.0), width - 2.5, rng.uniform(4.0, 7.0)):
                    for floor in range(1, floors):
                        self.box(
                            side.point(a + b + 1.2, front - 0.6),
                            z + floor * style.floor_height,
                            2.4,
                            1.2,
                            1.0,
                            side.yaw,
                            Material.FACADE,
                        )
            a += width
            if rng.random() < style.building_gap_probability:
                gap = rng.uniform(*style.building_gap)
                if rng.random() < 0.6:  # a courtyard wall closes the gap
                    self.strip(
                        side, a, min(a + gap, end), walk + 0.3, z, 0.3, rng.uniform(1.6, 2.6), "wall", Material.WALL
                    )
                a += gap

    def houses(self, side: Side, k: int) -> None:
        rng, style, z = self.rng, self.style, self.curb_height
        walk = float(side.section.sidewalk)
        margin = style.building_depth[1] + style.setback[1] + walk if k in (1, 3) else 0.0
        a = margin + rng.uniform(0.0, 4.0)
        end = side.length - margin
        while a < end - style.building_width[0] - 4.0:
            width = rng.uniform(*style.building_width)
            gap = rng.uniform(*style.building_gap)
            lot = width + gap
            setback = rng.uniform(*style.setback)
            depth = rng.uniform(*style.building_depth)
            floors = int(rng.integers(int(style.floors[0]), int(style.floors[1]) + 1))
            wall_h = floors * style.floor_height
            front = walk + setback
            centre = side.point(a + gap / 2 + width / 2, front + depth / 2)
            self.box(
                centre,
                z - SINK,
                width,
                depth,
                wall_h + SINK,
                side.yaw,
                Material.FACADE,
                floor_height=style.floor_height,
                bay=rng.uniform(2.5, 4.0),
            )
            ridge_along = rng.random() < 0.6
            self.box(
                centre,
                z + wall_h,
                width + 0.6,
                depth + 0.6,
                rng.uniform(2.0, 3.5),
                side.yaw,
                Material.ROOF,
                top=(1.0, 0.0) if ridge_along else (0.0, 1.0),
            )
            if rng.random() < style.yard_boundary_probability:
                kind = rng.choice(["fence", "wall", "hedge"], p=[0.45, 0.25, 0.3])
                a0, a1 = a + 3.2, a + lot  # a 3 m driveway gap at the start of the lot
                n = walk + 0.3
                if kind == "hedge":
                    self.strip(
                        side, a0, a1, n + 0.4, z, rng.uniform(0.6, 1.0), rng.uniform(0.9, 1.8), "wall", Material.FOLIAGE
                    )
                elif kind == "wall":
                    self.strip(side, a0, a1, n, z, 0.25, rng.uniform(0.5, 1.3), "wall", Material.WALL)
                else:
                    self.fence(side, a0, a1, n, z, rng.uniform(0.9, 1.5))
            if rng.random() < 0.3:
                self.car(side.point(a + 1.6, walk + 2.8), z, side.yaw + np.pi / 2, rng.uniform(4.0, 4.8))
            for _ in range(rng.poisson(style.yard_trees * lot / 100.0 + 0.5)):
                n = rng.uniform(walk + 1.5, front + depth + 6.0)
                b = rng.uniform(a + 4.0, a + lot)
                if front - 1.5 < n < front + depth + 1.5 and a + gap / 2 - 1.5 < b < a + gap / 2 + width + 1.5:
                    continue  # not inside the house
                self.tree(side.point(b, n), z, scale=rng.uniform(0.7, 1.2))
            for _ in range(rng.poisson(style.bushes * lot / 100.0)):
                n = rng.uniform(walk + 1.0, front - 0.5) if front > walk + 2.0 else walk + 1.0
                self.bush(side.point(rng.uniform(a + 3.5, a + lot), n), z)
            a += lot

    def fence(self, side: Side, a0: float, a1: float, n: float, z: float, height: float) -> None:
        for a in np.arange(a0, a1, self.rng.uniform(2.0, 3.0)):
            self.box(side.point(a, n), z, 0.08, 0.08, height, side.yaw, Material.FENCE)
        for level in (0.35, 0.85):
            self.strip(side, a0, a1, n, z + level * height, 0.04, 0.1, "wall", Material.FENCE)

    def backyards(self) -> None:
        u0, u1, v0, v1 = self.rect
        inset = self.style.building_depth[1] + self.style.setback[1] + 5.0
        if u1 - u0 < 2 * inset or v1 - v0 < 2 * inset:
            return
        area = (u1 - u0 - 2 * inset) * (v1 - v0 - 2 * inset)
        for _ in range(self.rng.poisson(self.style.yard_trees * area / 2500.0)):
            point = np.array([self.rng.uniform(u0 + inset, u1 - inset), self.rng.uniform(v0 + inset, v1 - inset)])
            self.tree(point, self.curb_height, scale=self.rng.uniform(0.9, 1.4))

    def country_side(self, side: Side, k: int) -> None:
        rng, style = self.rng, self.style
        length = side.length
        rail = None
        if rng.random() < style.guard_rail_probability:
            rail = n = rng.uniform(0.5, 1.2)
            a0, a1 = 2.0, length - 2.0
            self.strip(side, a0, a1, n, 0.45, 0.06, 0.32, "wall", Material.GUARD_RAIL)
            spacing = rng.uniform(2.0, 4.0)
            for a in np.arange(a0, a1, spacing):
                self.box(side.point(a, n + 0.12), 0.0, 0.1, 0.16, 0.75, side.yaw, Material.GUARD_RAIL)
        if style.delineator_spacing > 0:  # on the rail where there is one, else at the verge
            self.delineators(side, 0.3 if rail is None else rail - 0.05)
        band = style.country_band
        for _ in range(rng.poisson(style.country_trees * length / 100.0)):
            self.tree(side.point(rng.uniform(0, length), rng.uniform(*band)), 0.0, scale=rng.uniform(1.0, 1.6))
        for _ in range(rng.poisson(style.bushes * length / 100.0)):
            self.bush(side.point(rng.uniform(0, length), rng.uniform(3.0, band[1])), 0.0)
        if style.street_tree_probability and rng.random() < style.street_tree_probability:  # an avenue
            a = rng.uniform(5.0, 15.0)
            n = rng.uniform(2.5, 5.0)
            while a < length - 5.0:
                self.tree(side.point(a, n), 0.0, scale=rng.uniform(0.9, 1.3))
                a += rng.uniform(*style.street_tree_spacing)
        if rng.random() < 0.3:  # a hedgerow along part of the side
            a0 = rng.uniform(0, 0.5 * length)
            self.strip(
                side,
                a0,
                min(a0 + rng.uniform(40, 200), length),
                rng.uniform(6.0, 14.0),
                0.0,
                rng.uniform(1.5, 3.0),
                rng.uniform(1.5, 3.2),
                "wall",
                Material.FOLIAGE,
            )
        if rng.random() < style.yard_boundary_probability:
            a0 = rng.uniform(0, 0.5 * length)
            self.fence(side, a0, min(a0 + rng.uniform(30, 150), length), rng.uniform(4.0, 10.0), 0.0, 1.2)
        if style.name == "rural" and rng.random() < 0.5:  # utility poles
            n = rng.uniform(2.5, 4.0)
            for a in np.arange(rng.uniform(0, 20), length, rng.uniform(40, 55)):
                self.cylinder(side.point(a, n), -0.5, 0.13, rng.uniform(8.0, 9.5), Material.POLE, top_radius=0.1)
        if rng.random() < style.sign_probability:
            self.sign(side, rng.uniform(5.0, 20.0), 1.5, 0.0)
        if style.name == "highway" and rng.random() < 0.25:  # a few light poles near junctions
            for a in np.arange(rng.uniform(5, 30), min(300.0, length), rng.uniform(40, 60)):
                self.lamp(side, a, 2.0, 0.0)

    def delineators(self, side: Side, n: float) -> None:
        """White marker posts, 1 m tall, at a fixed spacing along the verge (as on German rural roads and
        highways): sparse, regular landmarks along a road that otherwise looks the same for kilometres."""
        for a in np.arange(
            self.rng.uniform(0.0, self.style.delineator_spacing), side.length, self.style.delineator_spacing
        ):
            self.box(side.point(a, n), 0.0, 0.12, 0.1, 1.05, side.yaw, Material.SIGN)

    def _owned_segments(self):
        """The block's south and west line segments between the junctions (each has one owner):
        (axis of the line, its index, along-axis of the strip, start, end)."""
        grid = self.grid
        for axis, line, cross_axis, first in ((AXIS_V, self.j, AXIS_U, self.i), (AXIS_U, self.i, AXIS_V, self.j)):

            def junction(k):  # half-width of the crossing road
                section = grid.section(cross_axis, k)
                return max(float(section.curb_offset), float(section.shoulder_edge))

            lo = float(grid.line_position(cross_axis, first)) + junction(first)
            hi = float(grid.line_position(cross_axis, first + 1)) - junction(first + 1)
            yield axis, line, 0 if axis == AXIS_V else 1, lo, hi

    def road_markings(self) -> None:
        """Centre lines, lane lines (dashed) and edge lines (solid) of the owned segments."""
        for axis, line, run_axis, lo, hi in self._owned_segments():
            section = self.grid.section(axis, line)
            lo, hi = lo + 1.0, hi - 1.0
            if not bool(section.markings) or hi - lo < 2.0:
                continue
            centre = float(self.grid.line_position(axis, line))
            median, lanes, lane_w = float(section.median), int(section.lanes), float(section.lane_width)
            highway = median > 0
            on, period = HIGHWAY_DASH if highway else DASH
            paint = [] if highway else [(0.0, True)]
            for k in range(1, lanes):
                paint += [(s * (median / 2 + k * lane_w), True) for s in (-1, 1)]
            if highway:
                paint += [(s * (median / 2 + 0.15), False) for s in (-1, 1)]
            if highway or lanes > 1:
                paint += [(s * (median / 2 + lanes * lane_w + 0.15), False) for s in (-1, 1)]
            for lateral, dashed in paint:
                width = 0.15 if dashed else 0.2
                if dashed:  # dashes in phase along the whole line
                    for start in np.arange(np.ceil(lo / period) * period, hi, period):
                        self.markings.add(
                            axis=run_axis, cross=centre + lateral, start=start, end=min(start + on, hi), width=width
                        )
                else:
                    self.markings.add(axis=run_axis, cross=centre + lateral, start=lo, end=hi, width=width)

    def median_barriers(self) -> None:
        """Highway medians of the block's south and west line segments."""
        if not self.grid.profile.road.median_barrier:
            return
        for axis, line, run_axis, lo, hi in self._owned_segments():
            lo, hi = lo + 8.0, hi - 8.0  # a gap at junctions
            if hi - lo > 1.0:
                self.strips.add(
                    axis=run_axis,
                    cross=float(self.grid.line_position(axis, line)),
                    start=lo,
                    end=hi,
                    z=0.0,
                    thickness=0.6,
                    height=0.85,
                    profile=PROFILE_NAMES.index("barrier"),
                    material=int(Material.CONCRETE),
                    albedo=float(albedo(Material.CONCRETE, self.rng.random())),
                )


def build_block(grid: RoadGrid, i: int, j: int) -> BlockLayout:
    return _BlockBuilder(grid, int(i), int(j)).build()
