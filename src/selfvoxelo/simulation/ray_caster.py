"""Ray casting against a triangle mesh with Embree (embreex, the engine behind trimesh's fast rays).

Embree gives the first triangle each ray hits within a maximum distance, the distance along the ray
and the triangle's normal. It works in float32, here in coordinates centred on the scene so they
stay small: distances agree with a float64 ray-plane intersection to ~30 um at 120 m, far below
the sensor's range noise. Rays are split over a small thread pool: embreex releases the GIL, so
two cores cast twice as fast.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import trimesh

from ..errors import SelfVoxeLOError
from .primitives import MeshPart

THREADS = max(1, min(4, os.cpu_count() or 1))
_POOL = ThreadPoolExecutor(THREADS, thread_name_prefix="raycast") if THREADS > 1 else None
CHUNK = 8192  # fewer rays are cast on the calling thread


def require_embree() -> None:
    if not trimesh.ray.has_embree:
        raise SelfVoxeLOError("the simulator needs Embree ray casting (embreex): pip install 'selfvoxelo[sim]'")


class RayScene:
    """An Embree scene of one mesh and the per-face data of the return model."""

    def __init__(self, part: MeshPart):
        self.part = part
        self.empty = part.triangle_count == 0
        if self.empty:
            return
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self.centre = part.vertices.mean(0)
        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(
            scene=self.scene,
            vertices=(part.vertices - self.centre).astype(np.float32),
            indices=part.faces.astype(np.int32),
        )
        self.scene.run(np.zeros((1, 3), np.float32), np.array([[0.0, 0.0, 1.0]], np.float32))  # commit (builds the BVH)

    @property
    def triangle_count(self) -> int:
        return self.part.triangle_count

    def _first(self, origins: np.ndarray, directions: np.ndarray, reach: np.ndarray) -> dict:
        return self.scene.run(origins, directions, dists=reach, output=1)

    def cast(
        self, origins: np.ndarray, directions: np.ndarray, max_distance: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance along unit `directions` to the first hit within `max_distance` (inf where none),
        the face hit (-1) and the cosine of the incidence angle (0 where none)."""
        n = len(directions)
        if self.empty or n == 0:
            return np.full(n, np.inf), np.full(n, -1, dtype=np.int64), np.zeros(n)
        origins = np.asarray(origins, dtype=np.float64)
        local_origins = np.ascontiguousarray(np.broadcast_to((origins - self.centre).astype(np.float32), (n, 3)))
        local_directions = np.ascontiguousarray(directions, dtype=np.float32)
        reach = np.full(n, min(max_distance, 1e30), dtype=np.float32)
        if _POOL is None or n < 2 * CHUNK:
            results = [self._first(local_origins, local_directions, reach)]
        else:
            bounds = np.linspace(0, n, THREADS + 1).astype(int)
            chunks = [(local_origins[a:b], local_directions[a:b], reach[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]
            results = list(_POOL.map(lambda c: self._first(*c), chunks))
        face = np.concatenate([r["primID"] for r in results]).astype(np.int64)
        missed = np.concatenate([r["geomID"] for r in results]) < 0
        face[missed] = -1
        distance = np.concatenate([r["tfar"] for r in results]).astype(np.float64)
        distance[missed] = np.inf
        normal = np.concatenate([r["Ng"] for r in results])  # not normalised
        length = np.sqrt(np.einsum("ij,ij->i", normal, normal))
        cos = np.abs(np.einsum("ij,ij->i", normal, local_directions)) / np.maximum(length, 1e-30)
        cos[missed] = 0.0
        return distance, face, cos.astype(np.float64)
