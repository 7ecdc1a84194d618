"""spconv as an optional backend: its CUDA kernels on our layers' weights and SparseTensors.

Only for CUDA tensors with spconv installed (its CPU build gives wrong results at more than one
thread: docs/findings.md). Our weights ([K, C_in, C_out]) are rearranged into spconv's layout on
each call, so checkpoints and gradients stay those of the torch backend. spconv's own pair tables
live in the SparseTensor's cache (one indice dict per input), keyed per resolution for
submanifold layers and per layer for strided ones, so its inverse convolutions find their pairs.
"""

from __future__ import annotations

import functools

import torch
from torch.func import functional_call

from .tensor import Downsampling, SparseTensor


@functools.cache
def _spconv_importable() -> bool:
    try:
        import spconv.pytorch  # noqa: F401
    except ImportError:
        return False
    return True


def spconv_available(device: torch.device | str) -> bool:
    return torch.device(device).type == "cuda" and torch.cuda.is_available() and _spconv_importable()


def _spconv_weight(layer, module) -> torch.Tensor:
    """Our [K, C_in, C_out] weight in the layout of the spconv module's own weight."""
    kz, ky, kx = layer.kernel_size
    cin, cout = layer.in_channels, layer.out_channels
    w = layer.weight.view(kz, ky, kx, cin, cout)
    shape = tuple(module.weight.shape)
    if shape == (cout, kz, ky, kx, cin):  # KRSC, spconv >= 2.2 default
        return w.permute(4, 0, 1, 2, 3).contiguous()
    from spconv.constants import FILTER_HWIO

    if shape == (kz, ky, kx, cin, cout) and (FILTER_HWIO or cin != cout):
        return w.contiguous()
    if shape == (kz, ky, kx, cout, cin):
        return w.transpose(3, 4).contiguous()
    raise RuntimeError(f"unknown spconv weight layout {shape} for a {layer.kernel_size} {cin}->{cout} kernel")


def _module(layer, kind: str, indice_key: str):
    import spconv.pytorch as sp

    cached = getattr(layer, "_spconv_module", None)
    if cached is None:
        if kind == "subm":
            cached = sp.SubMConv3d(layer.in_channels, layer.out_channels, layer.kernel_size, bias=False)
        elif kind == "strided":
            cached = sp.SparseConv3d(
                layer.in_channels,
                layer.out_channels,
                layer.kernel_size,
                stride=layer.stride,
                padding=layer.padding,
                bias=False,
            )
        else:
            cached = sp.SparseInverseConv3d(layer.in_channels, layer.out_channels, layer.kernel_size, bias=False)
        cached = cached.to(layer.weight.device)
        object.__setattr__(layer, "_spconv_module", cached)  # not a submodule: no extra state dict entries
    cached.indice_key = indice_key
    return cached


def spconv_forward(layer, x: SparseTensor, record_index: int | None = None) -> SparseTensor:
    import spconv.pytorch as sp

    from .layers import SparseConv3d, SubMConv3d

    indice_dict = x.cache.setdefault("spconv_indice_dict", {})
    tensor = sp.SparseConvTensor(x.features, x.coords, list(x.spatial_shape), x.batch_size)
    tensor.indice_dict = indice_dict
    if isinstance(layer, SubMConv3d):
        module = _module(layer, "subm", f"subm{id(x.coords)}")
    elif isinstance(layer, SparseConv3d):
        module = _module(layer, "strided", layer.indice_key or f"down{id(layer)}")
    else:
        module = _module(layer, "inverse", x.history[record_index].indice_key)
    out = functional_call(module, {"weight": _spconv_weight(layer, module).to(x.features.dtype)}, (tensor,))
    features = out.features if layer.bias is None else out.features + layer.bias.to(out.features.dtype)
    if isinstance(layer, SubMConv3d):
        return x.replace_feature(features)
    if isinstance(layer, SparseConv3d):
        record = Downsampling(None, x.coords, x.spatial_shape, layer.kernel_size, module.indice_key)
        return SparseTensor(
            features,
            out.indices.int(),
            tuple(out.spatial_shape),
            x.batch_size,
            history=x.history + (record,),
            cache=x.cache,
        )
    record = x.history[record_index]
    return SparseTensor(
        features, record.in_coords, record.in_shape, x.batch_size, history=x.history[:record_index], cache=x.cache
    )
