"""Sparse 3D convolution in pure PyTorch (gather-GEMM-scatter), with spconv's names.

`SparseTensor(features, coords, spatial_shape, batch_size)` with int32 coords (batch, z, y, x);
layers `SubMConv3d`, `SparseConv3d`, `SparseInverseConv3d`; `SparseSequential` applies ordinary
modules (BatchNorm1d, ReLU) to the features; `SparseTensor.dense()` / `.bev()` densify.
"""

from .functional import sparse_conv
from .kernel_map import KernelMap, strided_map, submanifold_map
from .layers import BACKENDS, SparseConv3d, SparseInverseConv3d, SparseModule, SparseSequential, SubMConv3d, set_backend
from .spconv_backend import spconv_available
from .tensor import SparseTensor

__all__ = [
    "BACKENDS",
    "KernelMap",
    "SparseConv3d",
    "SparseInverseConv3d",
    "SparseModule",
    "SparseSequential",
    "SparseTensor",
    "SubMConv3d",
    "set_backend",
    "sparse_conv",
    "spconv_available",
    "strided_map",
    "submanifold_map",
]
