"""The network on sweeps (simulated, and real KITTI where present): shapes, unit quaternions,
determinism, independence of point order, the cached-encoding path, flow-head locations,
gradients, checkpoints."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from conftest import SAMPLES, sample_for

from selfvoxelo.config import load_config
from selfvoxelo.datasets import open_dataset
from selfvoxelo.errors import ConfigError, DataError
from selfvoxelo.geometry.torch_ops import quat_to_matrix
from selfvoxelo.model import build_model, load_checkpoint, load_model, save_checkpoint
from selfvoxelo.model.encoder import BEVProjection
from selfvoxelo.model.sparse import SparseTensor
from selfvoxelo.preprocess import voxelize_sweeps


@pytest.fixture(scope="module", params=SAMPLES)
def sweeps(request):
    seq = open_dataset(sample_for(request), "07")
    return [seq[i] for i in range(3)]


def pair(sweeps, config, batch=1):
    prev = voxelize_sweeps(sweeps[:batch], config.preprocess)
    curr = voxelize_sweeps(sweeps[1 : batch + 1], config.preprocess)
    return prev, curr


def assert_valid_output(out, prev, curr, batch):
    assert out.quaternion.shape == (batch, 4) and out.translation.shape == (batch, 3)
    assert out.rotation.shape == (batch, 3, 3)
    assert torch.allclose(out.quaternion.norm(dim=1), torch.ones(batch), atol=1e-6)
    assert (out.quaternion[:, 0] >= 0).all()
    assert torch.allclose(out.rotation, quat_to_matrix(out.quaternion), atol=1e-6)
    assert torch.allclose(out.rotation @ out.rotation.transpose(1, 2), torch.eye(3).expand(batch, 3, 3), atol=1e-5)
    assert out.confidence_prev.shape == (prev.features.shape[0],)
    assert out.confidence_curr.shape == (curr.features.shape[0],)
    for c in (out.confidence_prev, out.confidence_curr):
        assert ((c > 0) & (c < 1)).all()
    assert len(out.flows) >= 2
    for flow in out.flows:
        m = flow.centres.shape[0]
        assert m > 0 and flow.centres.shape == (m, 3) and flow.flow.shape == (m, 3) and flow.batch_index.shape == (m,)
        assert set(flow.batch_index.tolist()) == set(range(batch))
    tensors = [out.quaternion, out.translation, out.confidence_prev, out.confidence_curr] + [f.flow for f in out.flows]
    assert all(torch.isfinite(t).all() for t in tensors)


@pytest.mark.parametrize("name", ["paper", "small"])
def test_random_net_on_sweeps_gives_finite_outputs_and_unit_quaternions(sweeps, name):
    config = load_config(name)
    torch.manual_seed(0)
    net = build_model(config).eval()
    prev, curr = pair(sweeps, config)
    with torch.no_grad():
        out = net(prev, curr)
    assert_valid_output(out, prev, curr, 1)


def test_batch_of_two_pairs_in_training_mode(sweeps):
    config = load_config("small")
    net = build_model(config).train()
    prev, curr = pair(sweeps, config, batch=2)
    out = net(prev, curr)
    assert_valid_output(out, prev, curr, 2)
    # a stand-in loss on every output reaches every parameter
    loss = (
        out.translation.square().sum()
        + (1 - out.quaternion[:, 0]).sum()
        + out.confidence_prev.mean()
        + out.confidence_curr.mean()
        + sum(f.flow.square().mean() for f in out.flows)
    )
    loss.backward()
    missing = [n for n, p in net.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert not missing
    assert all(p.grad.abs().sum() > 0 for n, p in net.named_parameters() if "encoder.levels" in n)


def test_same_input_twice_gives_the_same_output(sweeps):
    config = load_config("small")
    net = build_model(config).eval()
    prev, curr = pair(sweeps, config)
    with torch.no_grad():
        a, b = net(prev, curr), net(prev, curr)
    assert torch.equal(a.quaternion, b.quaternion) and torch.equal(a.translation, b.translation)
    assert torch.equal(a.confidence_curr, b.confidence_curr)
    assert all(torch.equal(x.flow, y.flow) for x, y in zip(a.flows, b.flows))


@pytest.mark.parametrize("name", ["paper", "small"])
def test_shuffling_the_points_does_not_change_the_output(sweeps, name, rng):
    config = load_config(name)
    torch.manual_seed(1)
    net = build_model(config).eval()
    shuffled = [s[rng.permutation(len(s))] for s in sweeps[:2]]
    with torch.no_grad():
        a = net(*pair(sweeps, config))
        b = net(*pair(shuffled, config))
    assert torch.allclose(a.quaternion, b.quaternion, atol=1e-5)
    assert torch.allclose(a.translation, b.translation, atol=1e-5)
    assert torch.allclose(a.confidence_prev, b.confidence_prev, atol=1e-5)
    assert torch.allclose(a.confidence_curr, b.confidence_curr, atol=1e-5)
    for x, y in zip(a.flows, b.flows):
        assert torch.allclose(x.centres, y.centres, atol=1e-4) and torch.allclose(x.flow, y.flow, atol=1e-5)


def test_flow_centres_sit_on_the_current_sweeps_points(sweeps):
    """Voxel (y, x) belongs to BEV cell round(index / stride) (a stride-2 padded conv centres cell j
    on input cell 2j); a flow's centre is its cell's metric centre and the mean z of its points."""
    config = load_config("small")
    net = build_model(config).eval()
    prev, curr = pair(sweeps, config)
    with torch.no_grad():
        out = net(prev, curr)
    grid = curr.grid
    size, origin = np.array(grid.voxel_size[:2]), np.array(grid.extent_min[:2])
    yx = curr.coords.numpy()[:, [2, 3]].astype(np.int64)
    z, counts = curr.points.numpy()[:, 2], curr.counts.numpy()
    for flow, stage in zip(out.flows, config.model.flow_stages):
        stride = 8 * 2 ** (stage + 1)
        cell = np.floor((yx + stride // 2) / stride).astype(np.int64)  # (y, x) per voxel
        cells, inverse = np.unique(cell, axis=0, return_inverse=True)
        inverse = inverse.ravel()
        mean_z = np.bincount(inverse, z * counts) / np.bincount(inverse, counts)
        expected = np.column_stack(
            [
                origin[0] + (cells[:, 1] * stride + 0.5) * size[0],
                origin[1] + (cells[:, 0] * stride + 0.5) * size[1],
                mean_z,
            ]
        )
        assert np.allclose(flow.centres.numpy(), expected, atol=1e-4)


def test_bev_projection_equals_a_dense_1x1_conv(rng):
    coords = torch.from_numpy(np.argwhere(rng.random((2, 5, 6, 7)) < 0.3)).int()
    x = SparseTensor(torch.from_numpy(rng.normal(size=(len(coords), 4))).float(), coords, (5, 6, 7), 2)
    projection = BEVProjection(5, 4, 3)
    weight = projection.weight.detach().reshape(5 * 4, 3).t()[:, :, None, None]  # channel z * C + c
    assert torch.allclose(projection(x), F.conv2d(x.bev(), weight), atol=1e-5)


def test_checkpoint_round_trip_and_config_mismatch(tmp_path, sweeps):
    config = load_config("small")
    net = build_model(config).eval()
    path = tmp_path / "ckpt" / "last.pt"
    save_checkpoint(path, net, step=7)
    assert sorted(p.name for p in path.parent.iterdir()) == ["last.pt"]  # nothing left beside it
    state = load_checkpoint(path)
    assert state["config"] == config.to_dict() and state["step"] == 7
    assert state["code_version"].startswith(__import__("selfvoxelo").__version__)
    loaded = load_model(path).eval()
    prev, curr = pair(sweeps, config)
    with torch.no_grad():
        assert torch.equal(loaded(prev, curr).quaternion, net(prev, curr).quaternion)
    assert load_model(path, config="small").config.name == "small"
    with pytest.raises(ConfigError) as error:
        load_model(path, config="paper")
    message = str(error.value)
    assert "\n" not in message and "'small'" in message and "'paper'" in message and str(path) in message
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(DataError, match="junk.pt"):
        load_model(tmp_path / "junk.pt")


def test_outputs_feed_the_self_supervised_losses(sweeps):
    """NetOutput and the VoxelBatches carry what the losses take (per pair: voxel means, normals of
    P_t, confidences in voxel order, R and t); the objective's gradient reaches the network."""
    from selfvoxelo.losses import LossConfig, PairInputs, SelfSupervisedLoss

    config = load_config("small")
    net = build_model(config).train()
    prev, curr = pair(sweeps, config, batch=2)
    out = net(prev, curr)
    pairs = [
        PairInputs(
            prev.points[p],
            curr.points[c],
            curr.normals[c],
            out.confidence_prev[p],
            out.confidence_curr[c],
            out.rotation[i],
            out.translation[i],
        )
        for i, (p, c) in enumerate(zip(prev.sweep_slices(), curr.sweep_slices()))
    ]
    terms = SelfSupervisedLoss(LossConfig(icp_iterations=3))(pairs, out.flows)
    assert {"sr", "ra", "tr", "fs", "total"} <= set(terms) and torch.isfinite(terms["total"])
    terms["total"].backward()
    assert net.regressor.head[-1].weight.grad.abs().sum() > 0
    assert net.decoder.out.weight.grad.abs().sum() > 0
    assert all(head.body[-1].weight.grad.abs().sum() > 0 for head in net.flow_heads)
