"""Readers for single-sweep point files: KITTI `.bin`, `.pcd`, `.ply`, `.npy`.

Each returns float32 [N, 4] (x, y, z, reflectance) or raises a DataError that names the file and
the fault. Reflectance stored as 0-255 is scaled to [0, 1]; files without one get zeros.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import DataError

POINT_SUFFIXES = (".bin", ".pcd", ".ply", ".npy")
INTENSITY_NAMES = ("intensity", "reflectance", "remission", "i", "scalar_intensity")


def normalize_reflectance(values: np.ndarray) -> np.ndarray:
    """Reflectance in [0, 1]: values of a 0-255 scale (any above 1) are divided by 255."""
    values = np.asarray(values, dtype=np.float32)
    finite = values[np.isfinite(values)]
    if finite.size and finite.max() > 1.0:
        values = values / 255.0
    return np.clip(values, 0.0, 1.0)


def stack_fields(x, y, z, intensity=None) -> np.ndarray:
    out = np.empty((len(x), 4), dtype=np.float32)
    out[:, 0], out[:, 1], out[:, 2] = x, y, z
    out[:, 3] = 0.0 if intensity is None else normalize_reflectance(intensity)
    return out


def read_bin(path: Path) -> np.ndarray:
    size = os.path.getsize(path)
    if size % 16:
        raise DataError(
            path, f"size {size} bytes is not a multiple of 16 (4 float32 per point): truncated or not a KITTI .bin"
        )
    return np.fromfile(path, dtype=np.float32).reshape(-1, 4)


def read_pcd(path: Path) -> np.ndarray:
    import pypcd4

    try:
        cloud = pypcd4.PointCloud.from_path(path)
    except Exception as exc:  # pypcd4 raises many kinds; all mean "not a readable PCD"
        raise DataError(path, f"unreadable PCD file ({type(exc).__name__}: {str(exc)[:80]})") from None
    names = list(cloud.fields)
    if not {"x", "y", "z"} <= set(names):
        raise DataError(path, f"PCD file has no x, y, z fields (fields: {', '.join(names)})")
    data = cloud.numpy()
    column = {name: data[:, k] for k, name in enumerate(names)}
    intensity = next((column[n] for n in INTENSITY_NAMES if n in column), None)
    return stack_fields(column["x"], column["y"], column["z"], intensity)


def read_ply(path: Path) -> np.ndarray:
    from plyfile import PlyData

    try:
        vertex = PlyData.read(str(path))["vertex"]
    except Exception as exc:
        raise DataError(path, f"unreadable PLY file ({type(exc).__name__}: {str(exc)[:80]})") from None
    names = vertex.data.dtype.names or ()
    if not {"x", "y", "z"} <= set(names):
        raise DataError(path, "PLY vertices have no x, y, z properties")
    intensity = next((vertex[n] for n in INTENSITY_NAMES if n in names), None)
    return stack_fields(vertex["x"], vertex["y"], vertex["z"], intensity)


def read_npy(path: Path) -> np.ndarray:
    try:
        array = np.load(path, allow_pickle=False)
    except Exception as exc:
        raise DataError(path, f"unreadable .npy file ({type(exc).__name__})") from None
    if array.ndim != 2 or array.shape[1] < 3:
        raise DataError(path, f"expected an [N, 3] or [N, 4] array, found shape {array.shape}")
    intensity = array[:, 3] if array.shape[1] > 3 else None
    return stack_fields(array[:, 0], array[:, 1], array[:, 2], intensity)


_READERS = {".bin": read_bin, ".pcd": read_pcd, ".ply": read_ply, ".npy": read_npy}


def read_point_file(path: str | Path) -> np.ndarray:
    path = Path(path)
    reader = _READERS.get(path.suffix.lower())
    if reader is None:
        raise DataError(path, f"unknown point-file type (readable: {', '.join(POINT_SUFFIXES)})")
    if not path.is_file():
        raise DataError(path, "sweep file not found")
    return reader(path)
