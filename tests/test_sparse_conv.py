"""The sparse convolution against dense conv3d / conv_transpose3d, gradcheck, and a brute-force
neighbour gather on a real sweep at 2 threads. Every test runs once per implementation
(`conv_path`): the gather-GEMM on every map, in blocks of a few rows so that tiny grids span
several, and the gather-GEMM-scatter on every map."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from selfvoxelo.model.sparse import (
    SparseConv3d,
    SparseInverseConv3d,
    SparseSequential,
    SparseTensor,
    SubMConv3d,
    spconv_available,
)


@pytest.fixture(params=["gather", "pairs"], autouse=True)
def conv_path(request, monkeypatch):
    from selfvoxelo.model.sparse import functional

    if request.param == "gather":
        monkeypatch.setattr(functional, "GATHER_EVERY_MAP", (torch.float32, torch.float64, torch.bfloat16))
        if "kitti_sweeps" not in request.fixturenames:  # a real sweep spans many blocks of the default size
            monkeypatch.setattr(functional, "GATHER_BLOCK", 27 * 4 * 7)
    else:
        monkeypatch.setattr(functional, "GATHER_MAX_CHANNELS", 0)
    return request.param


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
    weight_t = up.weight.detach().view(3, 3, 3, 4, 2).permute(3, 4, 0, 1, 2)  # [C_in, C_out, k, k, k]
    out_pad = tuple(s - (o - 1) * 2 + 2 - 3 for s, o in zip(x.spatial_shape, y.spatial_shape))
    expected = F.conv_transpose3d(y.dense(), weight_t, stride=2, padding=1, output_padding=out_pad)
    assert tuple(expected.shape[2:]) == x.spatial_shape
    assert torch.allclose(z.features, at_active(expected, x.coords), atol=1e-12)


def test_inverse_conv_undoes_the_most_recent_or_the_named_downsampling(rng):
    x = random_sparse(rng, shape=(9, 9, 9), density=0.3, dtype=torch.float32)
    d1 = SparseConv3d(3, 3, indice_key="first")
    d2 = SparseConv3d(3, 3)
    y1 = d1(x)
    y2 = d2(y1)
    back_one = SparseInverseConv3d(3, 3)(y2)
    assert torch.equal(back_one.coords, y1.coords) and len(back_one.history) == 1
    back_named = SparseInverseConv3d(3, 3, indice_key="first")(back_one)
    assert torch.equal(back_named.coords, x.coords) and back_named.history == ()
    with pytest.raises(ValueError, match="undo the later ones first"):
        SparseInverseConv3d(3, 3, indice_key="first")(y2)
    with pytest.raises(ValueError, match="not down-sampled"):
        SparseInverseConv3d(3, 3)(x)


def test_int64_keys_give_the_maps_of_int32_keys(rng):
    """A batch whose grids hold more cells than int32 keys reach (batch index 500 of the paper grid)
    builds its maps with int64 keys: the same pairs as the same voxels in batch 0."""
    from selfvoxelo.model.sparse.kernel_map import key_dtype, strided_map, submanifold_map

    shape = (40, 768, 1408)
    cells = rng.integers(0, [40, 768, 1408], size=(3000, 3))
    cells[1500:] = cells[:1500] + rng.integers(-1, 2, size=(1500, 3))  # neighbours to find
    cells = np.unique(np.clip(cells, 0, np.array(shape) - 1), axis=0)
    low = torch.from_numpy(np.c_[np.zeros(len(cells)), cells]).int()
    high = low.clone()
    high[:, 0] = 500
    for cells_per_grid in (42 * 770 * 1410, 20 * 384 * 704):  # the submanifold's padded grid, the strided output
        assert key_dtype(low, cells_per_grid) == torch.int32 and key_dtype(high, cells_per_grid) == torch.int64
    a, b = submanifold_map(low, shape, (3, 3, 3)), submanifold_map(high, shape, (3, 3, 3))
    assert a.pair_counts == b.pair_counts and sum(a.pair_counts) > len(cells)
    assert torch.equal(a.in_index, b.in_index) and torch.equal(a.out_index, b.out_index)
    (sa, ca, _), (sb, cb, _) = (strided_map(c, shape, (3, 3, 3), (2, 2, 2), (1, 1, 1)) for c in (low, high))
    assert torch.equal(sa.in_index, sb.in_index) and torch.equal(sa.out_index, sb.out_index)
    assert torch.equal(ca[:, 1:], cb[:, 1:]) and (cb[:, 0] == 500).all()


def test_dense_index_and_sorted_search_give_the_same_map(rng, monkeypatch):
    """Both ways of building a submanifold map, on three shuffled grids of clustered voxels: the
    same table, and the same pairs through each offset."""
    from selfvoxelo.model.sparse import kernel_map

    x = random_sparse(rng, shape=(9, 30, 40), batch=3, density=0.2)
    perm = torch.from_numpy(rng.permutation(x.coords.shape[0]))
    coords = x.coords[perm]
    for kernel in ((3, 3, 3), (1, 3, 5)):
        looked_up = kernel_map.submanifold_map(coords, x.spatial_shape, kernel)
        monkeypatch.setattr(kernel_map, "DENSE_LOOKUP_CELLS", 0)
        searched = kernel_map.submanifold_map(coords, x.spatial_shape, kernel)
        monkeypatch.undo()
        assert "table" in vars(looked_up) and "table" not in vars(searched)
        assert torch.equal(looked_up.table, searched.table)
        assert looked_up.pair_counts == searched.pair_counts and sum(searched.pair_counts) > coords.shape[0]
        for a, b in zip(looked_up.in_index.split(looked_up.pair_counts), searched.in_index.split(searched.pair_counts)):
            assert torch.equal(a.sort().values, b.sort().values)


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
    weights = [dense_weight(layer).clone().requires_grad_(True) for layer in layers[:3]]
    weight_t = layers[3].weight.detach().view(3, 3, 3, 4, 2).permute(3, 4, 0, 1, 2).clone().requires_grad_(True)
    biases = [layer.bias.detach().clone().requires_grad_(True) for layer in layers]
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


def test_input_order_does_not_matter(rng):
    """Shuffled voxels (an unsorted input) give the same features per voxel."""
    x = random_sparse(rng, shape=(8, 8, 8), batch=2, density=0.3)
    perm = torch.from_numpy(rng.permutation(x.coords.shape[0]))
    shuffled = SparseTensor(x.features[perm], x.coords[perm], x.spatial_shape, x.batch_size)
    net = SparseSequential(SubMConv3d(3, 4), SparseConv3d(4, 4), SubMConv3d(4, 4), SparseInverseConv3d(4, 2)).double()
    a, b = net(x), net(shuffled)
    assert torch.equal(b.coords, x.coords[perm])
    assert torch.allclose(b.features, a.features[perm], atol=1e-12)


@pytest.mark.skipif(not spconv_available("cuda"), reason="needs CUDA and spconv")
def test_spconv_backend_equals_torch_backend(rng):
    from selfvoxelo.model.sparse import set_backend

    x = random_sparse(rng, shape=(20, 24, 28), batch=2, density=0.1, channels=4, dtype=torch.float32)
    x = SparseTensor(x.features.cuda(), x.coords.cuda(), x.spatial_shape, x.batch_size)
    net = SparseSequential(SubMConv3d(4, 8), SparseConv3d(8, 8), SubMConv3d(8, 8), SparseInverseConv3d(8, 4)).cuda()
    reference = net(x)
    set_backend(net, "spconv")
    out = net(SparseTensor(x.features, x.coords, x.spatial_shape, x.batch_size))
    order_ref = torch.argsort(
        reference.coords[:, 0].long() * 10**9
        + reference.coords[:, 1].long() * 10**6
        + reference.coords[:, 2].long() * 10**3
        + reference.coords[:, 3].long()
    )
    order_out = torch.argsort(
        out.coords[:, 0].long() * 10**9
        + out.coords[:, 1].long() * 10**6
        + out.coords[:, 2].long() * 10**3
        + out.coords[:, 3].long()
    )
    assert torch.equal(reference.coords[order_ref], out.coords[order_out])
    assert torch.allclose(reference.features[order_ref], out.features[order_out], atol=1e-4)


# --- a real sweep at 2 threads against a brute-force neighbour gather (scipy KD-tree + sparse matrices)


def brute_force_pairs(out_centres: np.ndarray, in_coords: np.ndarray):
    """(out row, in row, offset) of every input within one cell (Chebyshev) of an output centre,
    offset = (in - centre + 1) in the order of a conv3d weight's kernel axes."""
    from scipy.spatial import cKDTree

    tree = cKDTree(in_coords)
    neighbours = tree.query_ball_point(out_centres, r=1.0, p=np.inf)
    out_rows = np.repeat(np.arange(len(out_centres)), [len(n) for n in neighbours])
    in_rows = np.concatenate([np.asarray(n, dtype=np.int64) for n in neighbours])
    d = in_coords[in_rows] - out_centres[out_rows] + 1
    return out_rows, in_rows, (d[:, 0] * 9 + d[:, 1] * 3 + d[:, 2]).astype(np.int64)


def reference_conv(x: np.ndarray, weight: np.ndarray, grad: np.ndarray, pairs, n_out: int):
    """out = sum_k S_k x W_k with S_k the [n_out, n_in] pair matrix of offset k; and the gradients
    of <out, grad> with respect to x and W."""
    import scipy.sparse as sp

    out_rows, in_rows, offsets = pairs
    out = np.zeros((n_out, weight.shape[2]))
    grad_x = np.zeros_like(x)
    grad_w = np.zeros_like(weight)
    for k in range(weight.shape[0]):
        m = offsets == k
        S = sp.csr_matrix((np.ones(m.sum()), (out_rows[m], in_rows[m])), shape=(n_out, x.shape[0]))
        out += S @ (x @ weight[k])
        back = S.T @ grad
        grad_x += back @ weight[k].T
        grad_w[k] = x.T @ back
    return out, grad_x, grad_w


def run_layer(layer, x: SparseTensor, grad: torch.Tensor):
    features = x.features.clone().requires_grad_(True)
    y = layer(SparseTensor(features, x.coords, x.spatial_shape, x.batch_size, history=x.history, cache=x.cache))
    y.features.backward(grad)
    return y, features.grad, layer.weight.grad


def test_real_sweep_equals_brute_force_gather_at_two_threads(kitti_sweeps, rng):
    from selfvoxelo.config import PreprocessConfig
    from selfvoxelo.datasets import open_dataset
    from selfvoxelo.preprocess import voxelize_sweeps

    assert torch.get_num_threads() == 2  # tiny grids do not expose races; this runs at the target's 2
    batch = voxelize_sweeps([open_dataset(kitti_sweeps, "07")[0]], PreprocessConfig())
    coords = batch.coords
    assert coords.shape[0] == 40000
    cells = coords[:, 1:].numpy().astype(np.float64)
    torch.manual_seed(0)
    x = SparseTensor(torch.from_numpy(rng.normal(size=(len(coords), 16))).float(), coords, batch.grid.shape, 1)

    def check(layer, x_in, out_pairs, n_out):
        grad = torch.from_numpy(rng.normal(size=(n_out, layer.out_channels))).float()
        y, grad_x, grad_w = run_layer(layer, x_in, grad)
        ref, ref_gx, ref_gw = reference_conv(
            x_in.features.double().numpy(),
            layer.weight.detach().double().numpy(),
            grad.double().numpy(),
            out_pairs,
            n_out,
        )
        ref = ref + layer.bias.detach().double().numpy()
        scale = np.abs(ref).max()
        assert np.abs(y.features.detach().numpy() - ref).max() < 1e-5 * scale
        assert np.abs(grad_x.numpy() - ref_gx).max() < 1e-5 * np.abs(ref_gx).max()
        assert np.abs(grad_w.numpy() - ref_gw).max() < 1e-5 * np.abs(ref_gw).max()
        return y

    subm = SubMConv3d(16, 32)
    check(subm, x, brute_force_pairs(cells, cells), len(cells))

    # strided: outputs are the cells q with an input within one cell of 2q
    down = SparseConv3d(16, 24, 3, stride=2, padding=1)
    y = down(x)
    out_cells = y.coords[:, 1:].numpy().astype(np.float64)
    shifts = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij"), -1).reshape(-1, 3)
    candidates = np.unique(np.floor((cells[:, None, :] + shifts) / 2).reshape(-1, 3), axis=0)
    candidates = candidates[np.all((candidates >= 0) & (candidates < np.array(y.spatial_shape)), axis=1)]
    from scipy.spatial import cKDTree

    reached = np.array([len(n) > 0 for n in cKDTree(cells).query_ball_point(2 * candidates, r=1.0, p=np.inf)])
    assert np.array_equal(out_cells, candidates[reached])
    down_pairs = brute_force_pairs(2 * out_cells, cells)
    check(down, x, down_pairs, len(out_cells))

    # inverse: the strided pairs read backwards, back onto exactly the input voxels
    up = SparseInverseConv3d(24, 8)
    coarse = SparseTensor(
        torch.from_numpy(rng.normal(size=(len(out_cells), 24))).float(), y.coords, y.spatial_shape, 1, history=y.history
    )
    out_rows, in_rows, offsets = down_pairs
    z = check(up, coarse, (in_rows, out_rows, offsets), len(cells))
    assert torch.equal(z.coords, coords)


def test_bfloat16_features_stay_bfloat16_and_near_float32(rng):
    """Layers with float32 weights and bias on bfloat16 features compute in bfloat16 (float32 sums in
    the matmul): within bfloat16's rounding of the float32 result, through every kind of map."""
    x = random_sparse(rng, shape=(9, 8, 9), density=0.3, channels=8, dtype=torch.float32)
    net = SparseSequential(SubMConv3d(8, 16), SparseConv3d(16, 16), SubMConv3d(16, 16), SparseInverseConv3d(16, 8))
    with torch.no_grad():
        y32 = net(x).features
        y16 = net(x.replace_feature(x.features.bfloat16())).features
    assert y16.dtype == torch.bfloat16
    assert (y16.float() - y32).abs().max() < 0.02 * y32.abs().max()
