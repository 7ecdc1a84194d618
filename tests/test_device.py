"""The device path (`--device cuda`) computes what the CPU path does: preprocessing, the sparse
convolutions forward and backward, the network with its loss, a training step resumed from a
checkpoint, and `net` odometry. Each test runs on the device pytest was given and compares with
the CPU, so they skip unless one is:

    pytest tests/test_device.py --device cuda
"""

import copy
import csv
import shutil

import numpy as np
import pytest
import torch

from selfvoxelo.config import PreprocessConfig, load_config
from selfvoxelo.datasets import open_dataset
from selfvoxelo.geometry import relative_poses, rotation_angle
from selfvoxelo.losses import SelfSupervisedLoss
from selfvoxelo.model.checkpoint import build_model
from selfvoxelo.model.sparse import SparseConv3d, SparseInverseConv3d, SparseSequential, SparseTensor, SubMConv3d
from selfvoxelo.odometry import OdometryPipeline, Runtime, make_method
from selfvoxelo.preprocess import preprocess_sweep, voxelize_sweeps
from selfvoxelo.training import Trainer
from selfvoxelo.training.objective_module import SelfSupervisedModel

UNCAPPED = PreprocessConfig(max_voxels=10**6)


@pytest.fixture(autouse=True)
def full_float32(device):
    """Compare in full float32: cuDNN would run the trunk's convolutions in TF32 (10-bit mantissa),
    a precision choice, not the code path these tests check (`net` odometry keeps the default)."""
    if device.type == "cpu":
        pytest.skip("compares a device with the CPU: pytest tests/test_device.py --device cuda")
    saved = torch.backends.cudnn.allow_tf32, torch.backends.cuda.matmul.allow_tf32
    torch.backends.cudnn.allow_tf32 = torch.backends.cuda.matmul.allow_tf32 = False
    yield
    torch.backends.cudnn.allow_tf32, torch.backends.cuda.matmul.allow_tf32 = saved


def sweeps(kitti_sweeps, *frames) -> list[np.ndarray]:
    seq = open_dataset(kitti_sweeps, "07")
    return [seq[i] for i in frames]


def test_preprocessing(kitti_sweeps, device):
    """The same voxels; their means agree to float32 sums in another order. A point whose beam angle
    falls within an ulp of a range-image column edge may take the neighbour column on the GPU and
    get another normal, so normals are compared over 99.9 % of the voxels."""
    (raw,) = sweeps(kitti_sweeps, 0)
    points = torch.from_numpy(raw.copy())
    cpu, dev = preprocess_sweep(points, UNCAPPED), preprocess_sweep(points.to(device), UNCAPPED)
    assert torch.equal(cpu.coords, dev.coords.cpu()) and torch.equal(cpu.counts, dev.counts.cpu())
    features = dev.features.cpu()
    torch.testing.assert_close(features[:, [0, 1, 2, 6]], cpu.features[:, [0, 1, 2, 6]], atol=1e-4, rtol=0)
    normal_error = (features[:, 3:6] - cpu.features[:, 3:6]).abs().amax(1)
    assert float((normal_error > 1e-3).float().mean()) < 1e-3
    # the voxel cap keeps the same voxels but where mean ranges tie at the cut
    capped_cpu = preprocess_sweep(points, PreprocessConfig())
    capped_dev = preprocess_sweep(points.to(device), PreprocessConfig())
    assert capped_cpu.coords.shape == capped_dev.coords.shape
    kept = {tuple(c) for c in capped_cpu.coords.tolist()}
    assert sum(tuple(c) in kept for c in capped_dev.coords.cpu().tolist()) >= 0.999 * len(kept)


def test_sparse_convolutions_forward_and_backward(kitti_sweeps, device):
    """Both ways of convolving (the gather-GEMM at <= 32 channels, the gather-GEMM-scatter above)
    and the strided and inverse maps, on the ~40k voxels of a sweep."""
    (raw,) = sweeps(kitti_sweeps, 0)
    batch = voxelize_sweeps([raw], UNCAPPED)
    torch.manual_seed(0)
    features = torch.randn(batch.coords.shape[0], 7)
    net = SparseSequential(
        SubMConv3d(7, 16), SparseConv3d(16, 32), SubMConv3d(32, 64), SubMConv3d(64, 64), SparseInverseConv3d(64, 16)
    )
    results = []
    for on, layers in ((torch.device("cpu"), net), (device, copy.deepcopy(net).to(device))):
        x = features.to(on).requires_grad_(True)
        out = layers(SparseTensor(x, batch.coords.to(on), batch.grid.shape, 1))
        grad = torch.linspace(-1, 1, out.features.numel(), device=on).view_as(out.features)
        out.features.backward(grad)
        results.append([out.coords, out.features, x.grad, *(p.grad for p in layers.parameters())])
    assert torch.equal(results[0][0], results[1][0].cpu())
    for cpu, dev in zip(results[0][1:], results[1][1:]):
        cpu, dev = cpu.detach(), dev.detach().cpu()
        torch.testing.assert_close(dev, cpu, rtol=1e-4, atol=1e-4 * float(cpu.abs().max()))


def test_the_network_and_its_loss(kitti_sweeps, device):
    """The `small` net in training mode and the paper's objective on it, from the same weights."""
    config = load_config("small")
    torch.manual_seed(0)
    net = build_model(config)
    raw = sweeps(kitti_sweeps, 0, 1)
    results = []
    for on, model in ((torch.device("cpu"), net), (device, copy.deepcopy(net).to(device))):
        objective = SelfSupervisedModel(model.train(), SelfSupervisedLoss(config.loss).to(on))
        prev, curr = (voxelize_sweeps([sweep], config.preprocess, on) for sweep in raw)
        with torch.no_grad():
            out = model(prev, curr)
        losses = objective(prev, curr)
        losses["total"].backward()
        grad_norm = torch.stack([p.grad.norm() for p in model.parameters() if p.grad is not None]).norm()
        results.append((out.quaternion, out.translation, out.confidence_curr, losses["total"], grad_norm))
    for cpu, dev in zip(*results):
        torch.testing.assert_close(dev.detach().cpu(), cpu.detach(), rtol=1e-3, atol=1e-4)


def test_training_runs_and_resumes(kitti_sweeps, tmp_path, device):
    """Two steps on the device, then a resumed run: its weights land on the device and AdamW's step
    counts stay on the host (on the device, each step would sync with the host per parameter)."""
    root = tmp_path / "data"
    (root / "sequences").mkdir(parents=True)
    shutil.copytree(kitti_sweeps / "sequences" / "00", root / "sequences" / "00")
    config_path = tmp_path / "tiny.yaml"
    config_path.write_text(
        "base: small\ntrain:\n  batch_size: 1\n  checkpoint_every: 1\n  validate_every: 0\n  workers: 0\n"
    )
    config = load_config(config_path)
    summary = Trainer(config, root, ["00"], tmp_path / "run", max_steps=2, device=str(device), progress=False).run()
    with open(tmp_path / "run" / "log.csv") as f:
        totals = [float(row["total"]) for row in csv.DictReader(f)]
    assert summary.steps == 2 and len(totals) == 2 and np.isfinite(totals).all()
    resumed = Trainer(
        config, root, ["00"], tmp_path / "run", max_steps=2, resume=True, device=str(device), progress=False
    )
    model, _, optimizer, scheduler = resumed._build()
    resumed.checkpoints.restore(model, optimizer, scheduler, config)
    assert all(p.device.type == device.type for p in model.parameters())
    for state in optimizer.state.values():
        assert state["step"].device.type == "cpu" and state["exp_avg"].device.type == device.type


def test_net_odometry(kitti_sweeps, device):
    """The shipped model as odometry (TF32 as users get it), within 5 mm and 0.01 deg a frame of its
    CPU reading."""
    torch.backends.cudnn.allow_tf32 = True
    seq = open_dataset(kitti_sweeps, "07")
    motions = []
    for on in ("cpu", str(device)):
        result = OdometryPipeline(seq, make_method("net", runtime=Runtime(device=on)), progress=False).run()
        motions.append(relative_poses(result.poses))
    cpu, dev = motions
    assert np.abs(dev[:, :3, 3] - cpu[:, :3, 3]).max() < 5e-3
    assert np.degrees(rotation_angle(cpu[:, :3, :3].transpose(0, 2, 1) @ dev[:, :3, :3])).max() < 1e-2
