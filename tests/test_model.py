"""The network on real KITTI sweeps: shapes, unit quaternions, determinism, independence of point
order, the cached-encoding path, flow-head locations, gradients, checkpoints."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from selfvoxelo.config import load_config
from selfvoxelo.datasets import open_dataset
from selfvoxelo.errors import ConfigError, DataError
from selfvoxelo.geometry.torch_ops import quat_to_matrix
from selfvoxelo.model import build_model, load_checkpoint, load_model, save_checkpoint
from selfvoxelo.model.encoder import BEVProjection
from selfvoxelo.model.regression import bev_cost_volume
from selfvoxelo.model.sparse import SparseTensor
from selfvoxelo.preprocess import voxelize_sweeps


@pytest.fixture(scope="module")
def sweeps():
    from conftest import shared_path

    seq = open_dataset(shared_path("kitti_sweeps"), "07")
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
def test_random_net_on_real_sweeps_gives_finite_outputs_and_unit_quaternions(sweeps, name):
    config = load_config(name)
    torch.manual_seed(0)
    net = build_model(config).eval()
    prev, curr = pair(sweeps, config)
    with torch.no_grad():
        out = net(prev, curr)
    assert_valid_output(out, prev, curr, 1)


def test_grid_pooled_head_with_cost_volume_on_real_sweeps(sweeps):
    small = load_config("small")
    config = small.model_copy(
        update={
            "model": small.model.model_copy(
                update={"pool_cells": (6, 11), "head_negative_slope": 0.1, "bev_correlation": 2}
            )
        }
    )
    torch.manual_seed(0)
    net = build_model(config).train()
    prev, curr = pair(sweeps, config, batch=2)
    out = net(prev, curr)
    assert_valid_output(out, prev, curr, 2)
    out.translation.sum().backward()
    assert net.regressor.head[0].weight.grad.shape[1] == 128 * 6 * 11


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


def test_cached_encoding_gives_the_pair_result(sweeps):
    config = load_config("small")
    config = config.model_copy(
        update={
            "model": config.model.model_copy(
                update={"refine_passes": 1, "mirror_average": False, "reverse_average": False}
            )
        }
    )  # one reading
    net = build_model(config).eval()
    # odometry reads sweeps with the inference voxel cap (preprocess.inference_max_voxels)
    prev, curr = pair(sweeps, config.model_copy(update={"preprocess": config.preprocess.for_inference()}))
    with torch.no_grad():
        out = net(prev, curr)
        motion = net.regress(net.encode(prev).bev, net.encode(curr).bev)
        R, t = net.predict_motion(sweeps[0], sweeps[1])
        R2, t2 = net.motion_from_bev(net.encode_points(sweeps[0])[0], *net.encode_points(sweeps[1]))
        R_read, t_read = net.read_motion(motion, curr)  # small reads the flow fit
    assert torch.allclose(motion.quaternion, out.quaternion, atol=1e-5)
    assert torch.allclose(motion.translation, out.translation, atol=1e-5)
    assert R.shape == (3, 3) and t.shape == (3,) and R.dtype == np.float64
    # orthonormal in float64, not float32's 1e-7: odometry chains these rotations frame after frame
    assert np.abs(R.T @ R - np.eye(3)).max() < 1e-14 and np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    assert np.allclose(R, R_read[0].numpy(), atol=1e-5) and np.allclose(t, t_read[0].numpy(), atol=1e-5)
    assert np.allclose(R, R2) and np.allclose(t, t2)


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


def test_cost_volume_peaks_at_the_shift_between_the_maps(rng):
    prev = torch.from_numpy(rng.normal(size=(1, 64, 12, 14))).float()
    dy, dx, r = 1, -2, 2
    curr = torch.roll(prev, shifts=(dy, dx), dims=(2, 3))  # curr[y + dy, x + dx] = prev[y, x]
    volume = bev_cost_volume(prev, curr, r)
    assert volume.shape == (1, 25, 12, 14)
    inner = (slice(None), slice(None), slice(r, -r), slice(r, -r))  # away from the zero padding
    channel = (dy + r) * (2 * r + 1) + (dx + r)
    assert torch.equal(volume[inner].argmax(dim=1), torch.full((1, 8, 10), channel))
    assert torch.allclose(volume[0, channel, r:-r, r:-r], prev.square().mean(dim=1)[0, r:-r, r:-r])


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


def test_refinement_passes_shrink_a_shortfall_geometrically():
    """A reader that finds a fixed share f of whatever motion is left between its two sweeps (the
    truth by a rigid fit on known correspondences, scaled): after n passes (1 - f)^n of the rotation is
    left, exactly for a rotation about one axis (and of the translation, to 1 % here), which checks
    the order in which passes compose."""
    from selfvoxelo.geometry.rotations import so3_exp, so3_log
    from selfvoxelo.model.flow_fit import rigid_fit
    from selfvoxelo.model.network import moved_sweep

    share = 0.7

    def read(a, b, _voxels_b, _voxels_a):  # b = R a + t on known correspondences, then a share of it
        n = a.shape[0]
        R, t = rigid_fit(
            a[:, :3].double(),
            b[:, :3].double(),
            torch.full((n,), 1.0 / n, dtype=torch.float64),
            torch.zeros(n, dtype=torch.long),
            1,
        )
        return so3_exp(share * so3_log(R[0].numpy())), share * t[0].numpy()

    rng = np.random.default_rng(0)
    prev = torch.from_numpy(np.c_[rng.uniform(-30, 30, (500, 3)), rng.uniform(0, 1, 500)].astype(np.float32))
    R_true, t_true = so3_exp(np.array([0.0, 0.0, np.radians(8.0)])), np.array([1.2, -0.3, 0.05])
    curr = moved_sweep(prev, R_true, t_true)
    for passes in (1, 2, 3):
        config = load_config("small")
        config = config.model_copy(update={"model": config.model.model_copy(update={"refine_passes": passes})})
        net = build_model(config)
        R, t = net.refined_motion(prev, prev, curr, None, encode=lambda points: (points, None), read=read)
        left = np.degrees(np.linalg.norm(so3_log(R_true @ R.T)))
        assert left == pytest.approx((1 - share) ** passes * 8.0, abs=1e-3)
        assert np.linalg.norm(t - t_true) == pytest.approx((1 - share) ** passes * np.linalg.norm(t_true), rel=0.01)


def test_bfloat16_encoder_reads_nearly_the_float32_motion_and_training_stays_float32(sweeps, tmp_path):
    """bfloat16 keeps 8 mantissa bits (relative rounding 2^-9 a value) with float32 sums: the
    shipped model set to a bfloat16 encoder gives a BEV within 2 % of its float32 one and, read
    once by the plain flow fit (one pass, as it is, neither mirrored nor backwards: the robust
    fit's reweighting and further passes carry the rounding on, to 7 mm through the shipped
    reading), a motion within a millimetre on real sweeps; in training mode the key is not read."""
    import shutil

    from conftest import REPO

    from selfvoxelo.model.checkpoint import set_inference

    paths = {dtype: tmp_path / f"{dtype}.pt" for dtype in ("float32", "bfloat16")}
    for dtype, path in paths.items():
        shutil.copy(REPO / "models" / "selfvoxelo-small-sim.pt", path)
        set_inference(
            path,
            encoder_dtype=dtype,
            flow_fit_robust_m=0.0,
            mirror_average=False,
            reverse_average=False,
            refine_passes=1,
        )
    net32, net16 = load_model(paths["float32"]).eval(), load_model(paths["bfloat16"]).eval()
    assert net16.encoder.inference_dtype == torch.bfloat16
    _, curr = pair(sweeps, net32.config)
    with torch.no_grad():
        bev32, bev16 = net32.encode(curr).bev, net16.encode(curr).bev
        (R32, t32), (R16, t16) = (net.predict_motion(sweeps[0], sweeps[1]) for net in (net32, net16))
        net32.train(), net16.train()
        assert torch.equal(net32.encode(curr).bev, net16.encode(curr).bev)
    assert bev16.dtype == torch.float32 and not torch.equal(bev16, bev32)
    assert (bev16 - bev32).abs().max() < 0.02 * bev32.abs().max()
    assert np.abs(t16 - t32).max() < 1e-3
    assert np.degrees(np.arccos(np.clip((np.trace(R16.T @ R32) - 1) / 2, -1, 1))) < 0.01
