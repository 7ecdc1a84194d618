"""Sparse convolution layers with spconv's names and arguments.

A layer called on a SparseTensor returns one. Weights are [K, C_in, C_out] with offset
k = (kz * ky_size + ky) * kx_size + kx, the order of a dense conv3d weight's last three axes, so
`weight[k]` equals `conv3d.weight[:, :, kz, ky, kx].T`.

`indice_key` is accepted as in spconv. The torch backend needs none to share neighbour tables (they
are cached per coordinates in the tensor); SparseInverseConv3d uses it to choose which down-sampling
to undo when that is not the most recent one.

`backend` is "torch" (the gather-GEMM-scatter of `functional.py`, any device) or "spconv" (spconv's
CUDA kernels on the same weights, used for CUDA tensors where spconv is installed; elsewhere the
layer falls back to "torch", logged once). The model sets it from its config with `set_backend`.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ...errors import log
from .functional import sparse_conv
from .spconv_backend import spconv_available, spconv_forward
from .tensor import Downsampling, SparseTensor, triple

BACKENDS = ("torch", "spconv")
_FALLBACK_LOGGED = False


class SparseModule(nn.Module):
    """A module that takes and returns SparseTensors (SparseSequential passes it the tensor)."""


class _SparseConvolution(SparseModule):
    def __init__(self, in_channels: int, out_channels: int, kernel_size, bias: bool, indice_key: str | None):
        super().__init__()
        self.in_channels, self.out_channels = in_channels, out_channels
        self.kernel_size = triple(kernel_size)
        self.indice_key = indice_key
        self.backend = "torch"
        volume = math.prod(self.kernel_size)
        self.weight = nn.Parameter(torch.empty(volume, in_channels, out_channels))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        fan_in = self.weight.shape[0] * self.in_channels
        bound = math.sqrt(6.0 / fan_in)  # He-uniform: the layers are followed by ReLU
        nn.init.uniform_(self.weight, -bound, bound)
        if self.bias is not None:
            nn.init.zeros_(self.bias)

    def extra_repr(self) -> str:
        return f"{self.in_channels}, {self.out_channels}, kernel_size={self.kernel_size}, backend={self.backend}"

    def _output(self, x: SparseTensor, features: torch.Tensor, **changes) -> SparseTensor:
        if self.bias is not None:
            features = features + self.bias.to(features.dtype)
        fields = dict(coords=x.coords, spatial_shape=x.spatial_shape, history=x.history)
        fields.update(changes)
        return SparseTensor(
            features, fields["coords"], fields["spatial_shape"], x.batch_size, history=fields["history"], cache=x.cache
        )

    def _check(self, x: SparseTensor) -> None:
        if x.features.shape[1] != self.in_channels:
            raise ValueError(f"{type(self).__name__} expects {self.in_channels} channels, got {x.features.shape[1]}")

    def _use_spconv(self, x: SparseTensor) -> bool:
        if self.backend != "spconv":
            return False
        if spconv_available(x.features.device):
            return True
        global _FALLBACK_LOGGED
        if not _FALLBACK_LOGGED:
            log.warning("sparse_backend spconv needs CUDA tensors and spconv; using the torch backend")
            _FALLBACK_LOGGED = True
        return False


class SubMConv3d(_SparseConvolution):
    """Submanifold convolution: outputs at exactly the input voxels (Graham et al.)."""

    def __init__(
        self, in_channels: int, out_channels: int, kernel_size=3, bias: bool = True, indice_key: str | None = None
    ):
        super().__init__(in_channels, out_channels, kernel_size, bias, indice_key)

    def forward(self, x: SparseTensor) -> SparseTensor:
        self._check(x)
        if self._use_spconv(x):
            return spconv_forward(self, x)
        return self._output(x, sparse_conv(x.features, self.weight, x.submanifold_map(self.kernel_size)))


class SparseConv3d(_SparseConvolution):
    """Strided sparse convolution: an output is active when any input in its receptive field is."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size=3,
        stride=2,
        padding=1,
        bias: bool = True,
        indice_key: str | None = None,
    ):
        super().__init__(in_channels, out_channels, kernel_size, bias, indice_key)
        self.stride, self.padding = triple(stride), triple(padding)

    def forward(self, x: SparseTensor) -> SparseTensor:
        self._check(x)
        if self._use_spconv(x):
            return spconv_forward(self, x)
        kmap, coords, shape = x.strided_map(self.kernel_size, self.stride, self.padding)
        record = Downsampling(kmap, x.coords, x.spatial_shape, self.kernel_size, self.indice_key)
        return self._output(
            x,
            sparse_conv(x.features, self.weight, kmap),
            coords=coords,
            spatial_shape=shape,
            history=x.history + (record,),
        )


class SparseInverseConv3d(_SparseConvolution):
    """Undo a strided convolution: back to exactly its input voxels, through its pairs reversed
    (a transposed convolution restricted to those voxels). Undoes the most recent down-sampling of
    the tensor it is given, or the most recent one made with `indice_key` when that is set."""

    def __init__(
        self, in_channels: int, out_channels: int, kernel_size=3, bias: bool = True, indice_key: str | None = None
    ):
        super().__init__(in_channels, out_channels, kernel_size, bias, indice_key)

    def _record(self, x: SparseTensor) -> int:
        for i in range(len(x.history) - 1, -1, -1):
            if self.indice_key is None or x.history[i].indice_key == self.indice_key:
                record = x.history[i]
                if record.kernel_size != self.kernel_size:
                    raise ValueError(
                        f"SparseInverseConv3d kernel {self.kernel_size} does not match the "
                        f"down-sampling's {record.kernel_size}"
                    )
                if record.kmap is not None and record.kmap.n_out != x.features.shape[0]:
                    raise ValueError(
                        f"SparseInverseConv3d: the tensor has {x.features.shape[0]} voxels, not the "
                        f"{record.kmap.n_out} that down-sampling produced; undo the later ones first"
                    )
                return i
        wanted = f"with indice_key {self.indice_key!r}" if self.indice_key else "at all"
        raise ValueError(f"SparseInverseConv3d: the tensor was not down-sampled {wanted}")

    def forward(self, x: SparseTensor) -> SparseTensor:
        self._check(x)
        i = self._record(x)
        if self._use_spconv(x):
            return spconv_forward(self, x, i)
        record = x.history[i]
        features = sparse_conv(x.features, self.weight, record.kmap.transposed)
        return self._output(x, features, coords=record.in_coords, spatial_shape=record.in_shape, history=x.history[:i])


class SparseSequential(nn.Sequential):
    """Runs sparse modules on the tensor and ordinary ones (BatchNorm1d, ReLU...) on its features."""

    def forward(self, x: SparseTensor) -> SparseTensor:
        for module in self:
            x = module(x) if isinstance(module, SparseModule) else x.replace_feature(module(x.features))
        return x


def set_backend(model: nn.Module, backend: str) -> None:
    """Choose the implementation of every sparse convolution in `model`."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown sparse backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    for module in model.modules():
        if isinstance(module, _SparseConvolution):
            module.backend = backend
