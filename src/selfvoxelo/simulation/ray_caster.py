"""Ray casting against a triangle mesh with Embree (through trimesh + embreex).

Embree gives the first triangle each ray hits; the distance is then computed in float64 from that
triangle's plane (Embree works in float32). Rays are split over a small thread pool: embreex
releases the GIL, so two cores cast twice as fast.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import trimesh

from ..errors import SelfVoxeLOError
from .primitives import MeshPart, to_trimesh

THREADS = max(1, min(4, os.cpu_count() or 1))
_POOL = ThreadPoolExecutor(THREADS, thread_name_prefix="raycast") if THREADS > 1 else None


def require_embree() -> None:
    if not trimesh.ray.has_embree:
        raise SelfVoxeLOError("the simulator needs Embree ray casting: pip install embreex (trimesh found no embreex)")


class RayScene:
    """An Embree scene of one mesh and the per-face data of the return model."""

    def __init__(self, part: MeshPart):
        self.part = part
        self.empty = part.triangle_count == 0
        if self.empty:
            return
        triangles = part.vertices[part.faces]
        normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
        self.normals = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
        self.plane = (self.normals * triangles[:, 0]).sum(1)
        self.mesh = to_trimesh(part)
        self.mesh.ray.intersects_first(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))  # build the BVH now

    @property
    def triangle_count(self) -> int:
        return self.part.triangle_count

    def _first(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        return self.mesh.ray.intersects_first(origins, directions)

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance along unit `directions` to the first hit (inf where none) and the face (-1)."""
        n = len(directions)
        origins = np.broadcast_to(np.asarray(origins, dtype=np.float64), (n, 3))
        if self.empty or n == 0:
            return np.full(n, np.inf), np.full(n, -1, dtype=np.int64)
        if _POOL is None or n < 4096:
            face = self._first(origins, directions)
        else:
            bounds = np.linspace(0, n, THREADS + 1).astype(int)
            chunks = [(origins[a:b], directions[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]
            face = np.concatenate(list(_POOL.map(lambda c: self._first(*c), chunks)))
        face = np.asarray(face, dtype=np.int64)
        hit = face >= 0
        distance = np.full(n, np.inf)
        f = face[hit]
        normal = self.normals[f]
        denominator = (normal * directions[hit]).sum(1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.plane[f] - (normal * origins[hit]).sum(1)) / denominator
        t = np.where(np.isfinite(t) & (t > 0), t, np.inf)
        distance[hit] = t
        face[~np.isfinite(distance)] = -1
        return distance, face
