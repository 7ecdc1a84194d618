"""SparseTensor: active voxels of a batch of grids, their features, and how they were reached.

`coords` are int32 [N, 4] (batch, z, y, x) as in spconv; `spatial_shape` is (D, H, W) in cells
along (z, y, x). A tensor carries its down-sampling history (one record per strided convolution
that led to it) so that `SparseInverseConv3d` can undo the most recent one without a key, and a
cache of kernel maps shared by every tensor derived from the same input: layers at one resolution
build their neighbour table once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from .kernel_map import KernelMap, Triple, strided_map, submanifold_map


@dataclass(frozen=True)
class Downsampling:
    """What a strided convolution did, kept so an inverse convolution can undo it."""

    kmap: KernelMap
    in_coords: torch.Tensor
    in_shape: Triple
    kernel_size: Triple
    indice_key: str | None


def triple(value: int | tuple[int, ...] | list[int]) -> Triple:
    if isinstance(value, int):
        return (value, value, value)
    if len(value) != 3:
        raise ValueError(f"expected an int or three ints, got {value}")
    return tuple(int(v) for v in value)


class SparseTensor:
    def __init__(
        self,
        features: torch.Tensor,
        coords: torch.Tensor,
        spatial_shape,
        batch_size: int,
        *,
        history: tuple[Downsampling, ...] = (),
        cache: dict | None = None,
    ):
        if coords.dim() != 2 or coords.shape[1] != 4 or coords.dtype != torch.int32:
            raise ValueError(f"coords must be int32 [N, 4] (batch, z, y, x), got {coords.dtype} {tuple(coords.shape)}")
        if features.dim() != 2 or features.shape[0] != coords.shape[0]:
            raise ValueError(f"features must be [N, C] with N = {coords.shape[0]}, got {tuple(features.shape)}")
        self.features = features
        self.coords = coords
        self.spatial_shape = triple(spatial_shape)
        self.batch_size = int(batch_size)
        self.history = history
        self.cache: dict[Any, Any] = {} if cache is None else cache

    def __repr__(self) -> str:
        return (
            f"SparseTensor({self.features.shape[0]} voxels x {self.features.shape[1]} channels, "
            f"shape {self.spatial_shape}, batch {self.batch_size}, {len(self.history)} down-samplings)"
        )

    def replace_feature(self, features: torch.Tensor) -> SparseTensor:
        """The same voxels with new features (spconv's name for it)."""
        return SparseTensor(
            features, self.coords, self.spatial_shape, self.batch_size, history=self.history, cache=self.cache
        )

    def _cached(self, key: tuple, build):
        # The entry keeps its coords alive, so id(coords) cannot be reused while the entry exists.
        if key not in self.cache:
            self.cache[key] = (self.coords, build())
        return self.cache[key][1]

    def submanifold_map(self, kernel_size: Triple) -> KernelMap:
        return self._cached(
            ("subm", id(self.coords), kernel_size),
            lambda: submanifold_map(self.coords, self.spatial_shape, kernel_size),
        )

    def strided_map(self, kernel_size: Triple, stride: Triple, padding: Triple):
        """(KernelMap, output coords, output shape), shared by every layer with these parameters."""
        return self._cached(
            ("strided", id(self.coords), kernel_size, stride, padding),
            lambda: strided_map(self.coords, self.spatial_shape, kernel_size, stride, padding),
        )

    def dense(self) -> torch.Tensor:
        """[B, C, D, H, W] dense grid, zeros at inactive cells."""
        B, C = self.batch_size, self.features.shape[1]
        D, H, W = self.spatial_shape
        c = self.coords.long()
        row = ((c[:, 0] * D + c[:, 1]) * H + c[:, 2]) * W + c[:, 3]
        grid = self.features.new_zeros((B * D * H * W, C)).index_put((row,), self.features)
        return grid.view(B, D, H, W, C).permute(0, 4, 1, 2, 3)

    def bev(self) -> torch.Tensor:
        """Bird's-eye view [B, D * C, H, W]: z folded into channels (channel z * C + c), in
        channels-last memory (the layout CPU conv2d prefers); zeros at empty cells."""
        B, C = self.batch_size, self.features.shape[1]
        D, H, W = self.spatial_shape
        c = self.coords.long()
        row = ((c[:, 0] * H + c[:, 2]) * W + c[:, 3]) * D + c[:, 1]
        grid = self.features.new_zeros((B * H * W * D, C)).index_put((row,), self.features)
        return grid.view(B, H, W, D * C).permute(0, 3, 1, 2)
