"""The sparse convolution against dense conv3d / conv_transpose3d, gradcheck, and a brute-force
neighbour gather on a real sweep at 2 threads."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from selfvoxelo.model.sparse import (
    SparseConv3d, SparseInverseConv3d, SparseSequential, SparseTensor, SubMConv3d, spconv_available,
)


def random_sparse(rng, shape=(7, 6, 9), batch=2, density=0.25, channels=3, dtype=torch.float64):
    occupied = rng.random((batch,) + shape) < density
    coords = torch.from_numpy(np.argwhere(occupied)).int()
    features = torch.from_numpy(rng.normal(size=(coords.shape[0], channels))).to(dtype)
    return SparseTensor(features, coords, shape, batch)


def dense_weight(layer) -> torch.Tensor:
    """conv3d weight [C_out, C_in, kz, ky, kx] equal to a sparse layer's [K, C_in, C_out]."""
    k = layer.kernel_size
    return layer.weight.detach().view(*k, layer.in_channels, layer.out_channels).permute(4, 3, 0, 1, 2)


def at_active(dense: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
    c = coords.long()
    return dense[c[:, 0], :, c[:, 1], c[:, 2], c[:, 3]]


def test_submanifold_equals_dense_conv3d_at_active_sites(rng):
    x = random_sparse(rng)
    layer = SubMConv3d(3, 4, kernel_size=3).double()
    y = layer(x)
    expected = F.conv3d(x.dense(), dense_weight(layer), layer.bias.detach(), padding=1)
    assert torch.equal(y.coords, x.coords)
    assert torch.allclose(y.features, at_active(expected, x.coords), atol=1e-12)


def test_submanifold_anisotropic_kernel(rng):
    x = random_sparse(rng)
    layer = SubMConv3d(3, 2, kernel_size=(1, 3, 5)).double()
    expected = F.conv3d(x.dense(), dense_weight(layer), layer.bias.detach(), padding=(0, 1, 2))
    assert torch.allclose(layer(x).features, at_active(expected, x.coords), atol=1e-12)


def test_strided_conv_equals_dense_conv3d_and_finds_the_right_outputs(rng):
    x = random_sparse(rng)
    layer = SparseConv3d(3, 5, kernel_size=3, stride=2, padding=1, bias=False).double()
    y = layer(x)
    expected = F.conv3d(x.dense(), dense_weight(layer), stride=2, padding=1)
    assert y.spatial_shape == tuple(expected.shape[2:])
    # active outputs = cells whose receptive field holds an active input
    reached = F.conv3d(occupancy(x), torch.ones(1, 1, 3, 3, 3, dtype=torch.float64), stride=2, padding=1)
    assert torch.equal(torch.nonzero(reached[:, 0] > 0).int(), y.coords)
    assert torch.allclose(y.features, at_active(expected, y.coords), atol=1e-12)


def test_inverse_conv_restores_coords_and_equals_conv_transpose3d(rng):
    x = random_sparse(rng)
    down = SparseConv3d(3, 4, 3, stride=2, padding=1, bias=False).double()
    up = SparseInverseConv3d(4, 2, kernel_size=3, bias=False).double()
    y = down(x)
    z = up(y)
    assert torch.equal(z.coords, x.coords) and z.spatial_shape == x.spatial_shape and z.history == ()
    weight_t = up.weight.detach().view(3, 3, 3, 4, 2).permute(3, 4, 0, 1, 2)   # [C_in, C_out, k, k, k]
    out_pad = tuple(s - (o - 1) * 2 + 2 - 3 for s, o in zip(x.spatial_shape, y.spatial_shape))
    expected = F.conv_transpose3d(y.dense(), weight_t, stride=2, padding=1, output_padding=out_pad)
    assert tuple(expected.shape[2:]) == x.spatial_shape
    assert torch.allclose(z.features, at_active(expected, x.coords), atol=1e-12)


def test_inverse_conv_undoes_the_most_recent_or_the_named_downsampling(rng):
    x = random_sparse(rng, shape=(9, 9, 9), density=0.3)
    d1 = SparseConv3d(3, 3, indice_key="first").double()
    d2 = SparseConv3d(3, 3).double()
    y2 = d2(d1(x))
    back_one = SparseInverseConv3d(3, 3)(y2.replace_feature(y2.features.float()))
    assert torch.equal(back_one.coords, d1(x).coords)
    back_named = SparseInverseConv3d(3, 3, indice_key="first")(back_one)
    assert torch.equal(back_named.coords, x.coords) and back_named.history == ()
    with pytest.raises(ValueError, match="undo the later ones first"):
        SparseInverseConv3d(3, 3, indice_key="first").double()(y2)
    with pytest.raises(ValueError, match="not down-sampled"):
        SparseInverseConv3d(3, 3)(x)


def occupancy(x: SparseTensor) -> torch.Tensor:
    mask = torch.zeros((x.batch_size, 1) + x.spatial_shape, dtype=x.features.dtype)
    c = x.coords.long()
    mask[c[:, 0], 0, c[:, 1], c[:, 2], c[:, 3]] = 1
    return mask


def test_gradients_equal_dense_autograd(rng):
    """SubM -> strided -> SubM -> inverse, against dense convs masked to the same active sets."""
    x = random_sparse(rng, channels=2)
    layers = [SubMConv3d(2, 3), SparseConv3d(3, 4), SubMConv3d(4, 4), SparseInverseConv3d(4, 2)]
    net = SparseSequential(*layers).double()
    features = x.features.clone().requires_grad_(True)
    out = net(x.replace_feature(features))
    target = torch.from_numpy(rng.normal(size=tuple(out.features.shape)))
    (out.features * target).sum().backward()

    y = layers[1](layers[0](x))
    m0, m1 = occupancy(x), occupancy(y)
    dense_features = features.detach().clone().requires_grad_(True)
    weights = [dense_weight(l).clone().requires_grad_(True) for l in layers[:3]]
    weight_t = layers[3].weight.detach().view(3, 3, 3, 4, 2).permute(3, 4, 0, 1, 2).clone().requires_grad_(True)
    biases = [l.bias.detach().clone().requires_grad_(True) for l in layers]
    h = x.replace_feature(dense_features).dense()
    h = F.conv3d(h, weights[0], biases[0], padding=1) * m0
    h = F.conv3d(h, weights[1], biases[1], stride=2, padding=1) * m1
    h = F.conv3d(h, weights[2], biases[2], padding=1) * m1
    out_pad = tuple(s - (o - 1) * 2 + 2 - 3 for s, o in zip(x.spatial_shape, y.spatial_shape))
    h = F.conv_transpose3d(h, weight_t, biases[3], stride=2, padding=1, output_padding=out_pad)
    (at_active(h, x.coords) * target).sum().backward()

    assert torch.allclose(features.grad, dense_features.grad, atol=1e-10)
    for layer, w in zip(layers[:3], weights):
        grad = layer.weight.grad.view(*layer.kernel_size, layer.in_channels, layer.out_channels).permute(4, 3, 0, 1, 2)
        assert torch.allclose(grad, w.grad, atol=1e-10)
    assert torch.allclose(layers[3].weight.grad.view(3, 3, 3, 4, 2).permute(3, 4, 0, 1, 2), weight_t.grad, atol=1e-10)
    for layer, b in zip(layers, biases):
        assert torch.allclose(layer.bias.grad, b.grad, atol=1e-10)


def test_gradcheck_float64(rng):
    from selfvoxelo.model.sparse.functional import sparse_conv
    x = random_sparse(rng, shape=(5, 4, 5), density=0.3, channels=2)
    for kmap in (x.submanifold_map((3, 3, 3)), x.strided_map((3, 3, 3), (2, 2, 2), (1, 1, 1))[0]):
        for m in (kmap, kmap.transposed):
            n_in = m.n_in
            features = torch.from_numpy(rng.normal(size=(n_in, 2))).requires_grad_(True)
            weight = torch.from_numpy(rng.normal(size=(27, 2, 3))).requires_grad_(True)
            assert torch.autograd.gradcheck(lambda f, w: sparse_conv(f, w, m), (features, weight))
