"""Triangle meshes of the simple shapes a town is made of, built for many instances at once.

Every builder takes arrays of instance parameters in world coordinates and returns one `MeshPart`:
vertices, faces and per-face attributes (material, albedo, label, instance id and, for facades,
the frame of their window pattern). Boxes may taper towards the top (a ridge roof is a box whose
top shrinks to a line); cylinders are n-gon prisms; blobs are icospheres with a per-vertex radial
noise (canopies, bushes); strips sweep a 2D profile along a polyline (curbs, walls, rails);
height fields cover ground patches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from .materials import LABEL

_BOX_FACES = np.array(
    [
        [0, 2, 1],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [0, 1, 5],
        [0, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
    ]
)
_BOX_CORNERS = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
WINDOW_FIELDS = 6  # tangent x, tangent y, along offset, base z, floor height, bay width


@dataclass
class MeshPart:
    vertices: np.ndarray  # [V, 3] float64, world frame
    faces: np.ndarray  # [F, 3] int64
    material: np.ndarray  # [F] uint8 (Material)
    albedo: np.ndarray  # [F] float32
    label: np.ndarray  # [F] uint16 (SemanticKITTI)
    instance: np.ndarray  # [F] uint16 (0: none)
    # [F, 6] float32 window pattern of facades: tangent x, tangent y, along offset, base z,
    # floor height, bay width (floor height 0: no windows)
    windows: np.ndarray

    @staticmethod
    def empty() -> MeshPart:
        return MeshPart(
            np.zeros((0, 3)),
            np.zeros((0, 3), np.int64),
            np.zeros(0, np.uint8),
            np.zeros(0, np.float32),
            np.zeros(0, np.uint16),
            np.zeros(0, np.uint16),
            np.zeros((0, WINDOW_FIELDS), np.float32),
        )

    @property
    def triangle_count(self) -> int:
        return len(self.faces)

    @staticmethod
    def concatenate(parts: list[MeshPart]) -> MeshPart:
        parts = [p for p in parts if p.triangle_count]
        if not parts:
            return MeshPart.empty()
        offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
        return MeshPart(
            vertices=np.concatenate([p.vertices for p in parts]),
            faces=np.concatenate([p.faces + o for p, o in zip(parts, offsets)]),
            material=np.concatenate([p.material for p in parts]),
            albedo=np.concatenate([p.albedo for p in parts]),
            label=np.concatenate([p.label for p in parts]),
            instance=np.concatenate([p.instance for p in parts]),
            windows=np.concatenate([p.windows for p in parts]),
        )

    def without_degenerate_faces(self) -> MeshPart:
        tri = self.vertices[self.faces]
        area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        keep = area2 > 1e-9
        if keep.all():
            return self
        return MeshPart(
            self.vertices,
            self.faces[keep],
            self.material[keep],
            self.albedo[keep],
            self.label[keep],
            self.instance[keep],
            self.windows[keep],
        )


def _attributes(count: int, per_instance_faces: int, material, albedo, label=None, instance=None):
    """Per-face attribute arrays from per-instance (or scalar) values."""

    def per_face(value, dtype):
        return np.repeat(np.broadcast_to(np.asarray(value, dtype=dtype), (count,)), per_instance_faces)

    material = np.broadcast_to(np.asarray(material, dtype=np.uint8), (count,))
    label = LABEL[material] if label is None else np.broadcast_to(np.asarray(label, dtype=np.uint16), (count,))
    return (
        per_face(material, np.uint8),
        per_face(albedo, np.float32),
        per_face(label, np.uint16),
        per_face(0 if instance is None else instance, np.uint16),
    )


def _rotate(local_xy: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Rotate [n, k, 2] local offsets by per-instance yaw [n]."""
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    x, y = local_xy[..., 0], local_xy[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def boxes(
    centre: np.ndarray,
    z_base: np.ndarray,
    size: np.ndarray,
    yaw: np.ndarray,
    material,
    albedo,
    label=None,
    instance=None,
    top_scale: np.ndarray | None = None,
    floor_height: np.ndarray | float = 0.0,
    bay_width: np.ndarray | float = 0.0,
    window_base: np.ndarray | None = None,
) -> MeshPart:
    """Boxes standing on `z_base`: size = (length along yaw, width, height); the top face is scaled by
    `top_scale` (sx, sy) about its centre (0 in one axis gives a ridge). Side faces of boxes with a
    floor height carry a window pattern (facades) whose floors count from `window_base` (default
    the box's base)."""
    centre = np.asarray(centre, dtype=np.float64).reshape(-1, 2)
    n = len(centre)
    if n == 0:
        return MeshPart.empty()
    size = np.broadcast_to(np.asarray(size, dtype=np.float64), (n, 3))
    yaw = np.broadcast_to(np.asarray(yaw, dtype=np.float64), (n,))
    z_base = np.broadcast_to(np.asarray(z_base, dtype=np.float64), (n,))
    scale = np.ones((n, 2)) if top_scale is None else np.broadcast_to(np.asarray(top_scale, dtype=np.float64), (n, 2))
    bottom = _BOX_CORNERS[None] * size[:, None, :2]
    top = bottom * scale[:, None, :]
    xy = _rotate(np.concatenate([bottom, top], axis=1), yaw) + centre[:, None, :]
    z = np.concatenate([np.zeros((n, 4)), np.ones((n, 4))], axis=1) * size[:, 2:3] + z_base[:, None]
    vertices = np.concatenate([xy, z[..., None]], axis=-1).reshape(-1, 3)
    faces = (_BOX_FACES[None] + 8 * np.arange(n)[:, None, None]).reshape(-1, 3)
    mat, alb, lab, inst = _attributes(n, 12, material, albedo, label, instance)
    windows = np.zeros((n, 12, WINDOW_FIELDS), np.float32)
    floor_height = np.broadcast_to(np.asarray(floor_height, dtype=np.float64), (n,))
    if np.any(floor_height > 0):
        corners = xy[:, :4]
        edge = np.roll(corners, -1, axis=1) - corners  # side k runs from corner k to k+1
        tangent = edge / np.maximum(np.linalg.norm(edge, axis=-1, keepdims=True), 1e-9)
        along0 = (corners * tangent).sum(-1)
        base = z_base if window_base is None else np.broadcast_to(np.asarray(window_base, np.float64), (n,))
        side = np.stack(
            [
                tangent[..., 0],
                tangent[..., 1],
                along0,
                np.repeat(base[:, None], 4, 1),
                np.repeat(floor_height[:, None], 4, 1),
                np.repeat(np.broadcast_to(np.asarray(bay_width, np.float64), (n,))[:, None], 4, 1),
            ],
            axis=-1,
        )
        windows[:, 4:] = np.repeat(side, 2, axis=1) * (floor_height[:, None, None] > 0)
    return MeshPart(vertices, faces, mat, alb, lab, inst, windows.reshape(-1, WINDOW_FIELDS)).without_degenerate_faces()


def cylinders(
    centre: np.ndarray,
    z_base: np.ndarray,
    radius: np.ndarray,
    height: np.ndarray,
    material,
    albedo,
    label=None,
    sides: int = 8,
    top_radius: np.ndarray | None = None,
    instance=None,
) -> MeshPart:
    """Vertical n-gon prisms (poles, trunks) with a top cap."""
    centre = np.asarray(centre, dtype=np.float64).reshape(-1, 2)
    n = len(centre)
    if n == 0:
        return MeshPart.empty()
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))
    top_radius = radius if top_radius is None else np.broadcast_to(np.asarray(top_radius, dtype=np.float64), (n,))
    height = np.broadcast_to(np.asarray(height, dtype=np.float64), (n,))
    z_base = np.broadcast_to(np.asarray(z_base, dtype=np.float64), (n,))
    angle = np.arange(sides) * (2 * np.pi / sides)
    ring = np.stack([np.cos(angle), np.sin(angle)], -1)
    xy = (
        np.concatenate([ring[None] * radius[:, None, None], ring[None] * top_radius[:, None, None]], 1)
        + centre[:, None]
    )
    z = np.concatenate([np.repeat(z_base[:, None], sides, 1), np.repeat((z_base + height)[:, None], sides, 1)], 1)
    vertices = np.concatenate([xy, z[..., None]], -1).reshape(-1, 3)
    k = np.arange(sides)
    k1 = (k + 1) % sides
    side_faces = np.concatenate([np.stack([k, k1, k1 + sides], 1), np.stack([k, k1 + sides, k + sides], 1)])
    cap = np.stack([np.full(sides - 2, sides), np.arange(1, sides - 1) + sides, np.arange(2, sides) + sides], 1)
    template = np.concatenate([side_faces, cap])
    faces = (template[None] + 2 * sides * np.arange(n)[:, None, None]).reshape(-1, 3)
    mat, alb, lab, inst = _attributes(n, len(template), material, albedo, label, instance)
    return MeshPart(vertices, faces, mat, alb, lab, inst, np.zeros((len(faces), WINDOW_FIELDS), np.float32))


_SPHERES: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _unit_sphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    if subdivisions not in _SPHERES:
        sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
        _SPHERES[subdivisions] = (
            np.asarray(sphere.vertices, dtype=np.float64),
            np.asarray(sphere.faces, dtype=np.int64),
        )
    return _SPHERES[subdivisions]


def blobs(
    centre: np.ndarray,
    z_centre: np.ndarray,
    radii: np.ndarray,
    radial_noise: np.ndarray,
    material,
    albedo,
    label=None,
    subdivisions: int = 1,
    instance=None,
) -> MeshPart:
    """Irregular ellipsoids: a unit icosphere scaled by `radii` (n, 3) and per-vertex factors
    `1 + radial_noise` (n, V) (canopies, bushes, hedges)."""
    centre = np.asarray(centre, dtype=np.float64).reshape(-1, 2)
    n = len(centre)
    if n == 0:
        return MeshPart.empty()
    unit, template = _unit_sphere(subdivisions)
    radii = np.broadcast_to(np.asarray(radii, dtype=np.float64), (n, 3))
    stretch = (1.0 + np.asarray(radial_noise, dtype=np.float64))[..., None]
    local = unit[None] * radii[:, None, :] * stretch
    origin = np.concatenate([centre, np.asarray(z_centre, dtype=np.float64).reshape(-1, 1)], 1)
    vertices = (local + origin[:, None, :]).reshape(-1, 3)
    faces = (template[None] + len(unit) * np.arange(n)[:, None, None]).reshape(-1, 3)
    mat, alb, lab, inst = _attributes(n, len(template), material, albedo, label, instance)
    return MeshPart(vertices, faces, mat, alb, lab, inst, np.zeros((len(faces), WINDOW_FIELDS), np.float32))


def sphere_vertex_count(subdivisions: int) -> int:
    return len(_unit_sphere(subdivisions)[0])


def strip(
    points_xy: np.ndarray,
    ground_z: np.ndarray,
    normals_xy: np.ndarray,
    profile: np.ndarray,
    closed: bool,
    material,
    albedo,
    label=None,
) -> MeshPart:
    """Sweep a 2D profile [(lateral, height), ...] along a polyline of P points (world xy, the
    ground height under each and the lateral unit direction at each)."""
    points_xy = np.asarray(points_xy, dtype=np.float64)
    p, k = len(points_xy), len(profile)
    if p < 2:
        return MeshPart.empty()
    xy = points_xy[:, None, :] + profile[None, :, 0:1] * normals_xy[:, None, :]
    z = ground_z[:, None] + profile[None, :, 1]
    vertices = np.concatenate([xy, z[..., None]], -1).reshape(-1, 3)
    edges = [(a, a + 1) for a in range(k - 1)] + ([(k - 1, 0)] if closed and k > 2 else [])
    seg = np.arange(p - 1)[:, None]
    faces = []
    for a, b in edges:
        i00, i01, i10, i11 = seg * k + a, seg * k + b, (seg + 1) * k + a, (seg + 1) * k + b
        faces.append(
            np.concatenate([np.stack([i00, i10, i11], -1), np.stack([i00, i11, i01], -1)], axis=0).reshape(-1, 3)
        )
    faces = np.concatenate(faces)
    mat, alb, lab, inst = _attributes(1, len(faces), material, albedo, label)
    return MeshPart(vertices, faces, mat, alb, lab, inst, np.zeros((len(faces), WINDOW_FIELDS), np.float32))


def height_field(x: np.ndarray, y: np.ndarray, z: np.ndarray, material, albedo, label=None) -> MeshPart:
    """A ground patch from [a, b] grids of vertex coordinates; faces are ordered quad by quad, the
    first triangle of every quad first, then the second ones."""
    a, b = x.shape
    if a < 2 or b < 2:
        return MeshPart.empty()
    vertices = np.stack([x, y, z], -1).reshape(-1, 3)
    idx = np.arange(a * b).reshape(a, b)
    q00, q01, q10, q11 = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.concatenate([np.stack([q00, q10, q11], 1), np.stack([q00, q11, q01], 1)])
    mat, alb, lab, inst = _attributes(1, len(faces), material, albedo, label)
    return MeshPart(vertices, faces, mat, alb, lab, inst, np.zeros((len(faces), WINDOW_FIELDS), np.float32))


def to_trimesh(part: MeshPart) -> trimesh.Trimesh:
    return trimesh.Trimesh(part.vertices, part.faces, process=False, validate=False)
