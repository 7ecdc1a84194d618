"""The flow-fit readout: the rigid fit recovers known motions, and the network reads its motion
through it on sweeps (simulated, and real KITTI where present); a checkpoint's inference settings."""

import numpy as np
import pytest
import torch
from conftest import SAMPLES, sample_for

from selfvoxelo.config import load_config
from selfvoxelo.geometry import se3_exp
from selfvoxelo.model import build_model, load_model, save_checkpoint
from selfvoxelo.model.flow import Flow
from selfvoxelo.model.flow_fit import motion_from_flows, planar_fit, rigid_fit
from selfvoxelo.preprocess import voxelize_sweeps


def motion(xi):
    T = torch.tensor(se3_exp(np.asarray(xi, dtype=np.float64)), dtype=torch.float64)
    return T[:3, :3], T[:3, 3]


def test_rigid_fit_recovers_two_motions_in_one_batch_and_ignores_zero_weights(rng):
    motions = [motion([0.8, -0.1, 0.02, 0.01, -0.02, 0.05]), motion([-0.3, 0.4, 0.0, 0.0, 0.0, -0.2])]
    points = torch.tensor(rng.uniform(-30, 30, (400, 3)))
    batch = torch.tensor([0] * 200 + [1] * 200)
    target = torch.stack([motions[b][0] @ p + motions[b][1] for p, b in zip(points, batch.tolist())])
    target[:20] += 5.0  # outliers of item 0, given no weight
    weight = torch.full((400,), 1.0 / 180)
    weight[:20] = 0.0
    weight[200:] = 1.0 / 200
    R, t = rigid_fit(points, target, weight, batch, 2)
    for b, (R_true, t_true) in enumerate(motions):
        assert torch.allclose(R[b], R_true, atol=1e-9) and torch.allclose(t[b], t_true, atol=1e-9)


def test_planar_fit_recovers_a_yaw_and_translation_and_drops_pitch_and_roll(rng):
    points = torch.tensor(rng.uniform(-30, 30, (300, 3)))
    batch = torch.tensor([0] * 150 + [1] * 150)
    weight = torch.full((300,), 1.0 / 150)
    planar = [motion([0.9, -0.2, 0.05, 0.0, 0.0, 0.04]), motion([-0.4, 0.3, 0.0, 0.0, 0.0, -0.3])]
    target = torch.stack([planar[b][0] @ p + planar[b][1] for p, b in zip(points, batch.tolist())])
    R, t = planar_fit(points, target, weight, batch, 2)
    for b, (R_true, t_true) in enumerate(planar):
        assert torch.allclose(R[b], R_true, atol=1e-9) and torch.allclose(t[b], t_true, atol=1e-9)
    # With a small pitch and roll in the motion of a street's points (a few metres of height), the
    # yaw and (for centred points) the translation stay the full motion's; R has no tilt left.
    R_full, t_full = motion([0.9, -0.2, 0.05, 0.004, -0.003, 0.04])
    street = points * torch.tensor([1.0, 1.0, 0.1], dtype=points.dtype)
    centred = street - street.mean(0)
    one_item = torch.zeros(300, dtype=torch.long)
    R, t = planar_fit(centred, centred @ R_full.T + t_full, torch.full((300,), 1 / 300), one_item, 1)
    assert R[0, 2, 2] == 1.0 and R[0, 0, 2] == 0.0 and R[0, 2, 0] == 0.0

    def yaw(m):
        return float(torch.atan2(m[1, 0], m[0, 0]))

    assert yaw(R[0]) == pytest.approx(yaw(R_full), abs=2e-4)
    assert torch.allclose(t[0], t_full, atol=1e-6)


@pytest.mark.parametrize("planar", [True, False])
def test_a_robust_fit_sees_past_cells_that_move_with_a_car(rng, planar):
    """A fifth of the cells moved 2.06 m with a car in two pairs: the plain fit is pulled a fifth of
    that off the ego-motion; after three Cauchy refits at 0.4 m those cells weigh 1/27 of another,
    which leaves under a tenth of the pull."""
    motions = [motion([0.9, -0.1, 0.0, 0.0, 0.0, 0.05]), motion([-0.4, 0.3, 0.0, 0.0, 0.0, -0.08])]
    flows = []
    for cells in (300, 120):  # two heads, a fine and a coarse one
        centres = torch.tensor(rng.uniform(-35, 35, (2 * cells, 3))) * torch.tensor([1.0, 1.0, 0.05])
        batch = torch.arange(2).repeat_interleave(cells)
        previous = torch.stack([motions[b][0].T @ (c - motions[b][1]) for c, b in zip(centres, batch.tolist())])
        previous += torch.tensor(rng.normal(0, 0.03, previous.shape))
        previous[::5, :2] -= torch.tensor([2.0, 0.5], dtype=previous.dtype)  # a car's cells
        flows.append(Flow(centres, batch, centres - previous))
    plain_R, plain_t = motion_from_flows(flows, 2, planar=planar)
    R, t = motion_from_flows(flows, 2, planar=planar, robust_m=0.4)
    for b, (R_true, t_true) in enumerate(motions):
        assert (plain_t[b] - t_true).norm() > 0.3
        assert (t[b] - t_true).norm() < 0.03 and (R[b] - R_true).abs().max() < 5e-4


def test_rigid_fit_returns_a_rotation_for_noisy_flat_points(rng):
    """Points on a plane plus noise: the fit must not return a reflection."""
    points = torch.tensor(np.c_[rng.uniform(-20, 20, (300, 2)), np.zeros(300)])
    target = points + torch.tensor(rng.normal(0, 0.3, (300, 3)))
    R, _ = rigid_fit(points, target, torch.full((300,), 1 / 300), torch.zeros(300, dtype=torch.long), 1)
    assert torch.allclose(R[0] @ R[0].T, torch.eye(3, dtype=R.dtype), atol=1e-9)
    assert torch.det(R[0]) == pytest.approx(1.0, abs=1e-9)


def test_motion_from_exact_flows_of_two_heads(rng):
    """Flows F(x) = x - R^T (x - t) (what L_fs supervises) give back (R, t); a head of few cells
    counts as much as one of many."""
    R, t = motion([1.1, 0.05, -0.01, 0.003, 0.004, 0.03])
    flows = []
    for cells in (500, 40):
        centres = torch.tensor(rng.uniform(-40, 40, (cells, 3)))
        flows.append(Flow(centres, torch.zeros(cells, dtype=torch.long), centres - (centres - t) @ R))
    R_fit, t_fit = motion_from_flows(flows, 1)
    assert torch.allclose(R_fit[0], R, atol=1e-9) and torch.allclose(t_fit[0], t, atol=1e-9)
    # a wrong coarse head moves the fit as much as a wrong fine head of the same error
    shifted = [
        Flow(f.centres, f.batch_index, f.flow + torch.tensor([0.2, 0.0, 0.0], dtype=torch.float64)) for f in flows
    ]
    dx = [
        float(motion_from_flows([shifted[0], flows[1]], 1)[1][0, 0] - t[0]),
        float(motion_from_flows([flows[0], shifted[1]], 1)[1][0, 0] - t[0]),
    ]
    # moved back 0.2 m less on half the weight: about 0.1 m more translation, either way
    assert dx[0] == pytest.approx(0.1, abs=2e-3) and dx[1] == pytest.approx(0.1, abs=2e-3)


@pytest.fixture(scope="module", params=SAMPLES)
def sweeps(request):
    from selfvoxelo.datasets import open_dataset

    seq = open_dataset(sample_for(request), "07")
    return [seq[i] for i in range(2)]


def test_network_reads_its_motion_from_the_flows_and_a_checkpoint_under_either_readout(sweeps, tmp_path):
    """One reading of the 6-DoF flow fit is the rigid fit to the network's flows, not its
    regression head; the readout is not part of the weights, so a checkpoint reads either way."""
    from selfvoxelo.inference import MotionPredictor

    config = load_config("small")
    assert config.inference.motion_readout == "flow_fit_planar" and config.loss.motion == "flow_fit"
    config = config.with_inference(
        motion_readout="flow_fit", refine_passes=1, mirror_average=False, reverse_average=False
    )
    torch.manual_seed(0)
    net = build_model(config).eval()
    prev, curr = (voxelize_sweeps([s], config.inference_preprocess()) for s in sweeps)  # as odometry reads them
    with torch.no_grad():
        out = net(prev, curr)
        R_fit, t_fit = motion_from_flows(out.flows, 1, robust_m=config.inference.flow_fit_robust_m)
    R, t = MotionPredictor(net).predict(sweeps[0], sweeps[1])
    assert np.allclose(R, R_fit[0].numpy(), atol=1e-5) and np.allclose(t, t_fit[0].numpy(), atol=1e-5)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-5) and np.linalg.det(R) == pytest.approx(1.0, abs=1e-5)
    assert not np.allclose(t, out.translation[0].numpy(), atol=1e-3)  # not the regression head's
    path = tmp_path / "net.pt"
    save_checkpoint(path, net)
    regression = config.model_copy(update={"loss": config.loss.model_copy(update={"motion": "regression"})})
    other = load_model(path, config=regression.with_inference(motion_readout="regression")).eval()
    R2, t2 = MotionPredictor(other).predict(sweeps[0], sweeps[1])
    assert np.allclose(R2, out.rotation[0].numpy(), atol=1e-5)
    assert np.allclose(t2, out.translation[0].numpy(), atol=1e-5)


def test_set_inference_changes_the_stored_settings_and_keeps_the_weights(tmp_path):
    from selfvoxelo.errors import ConfigError
    from selfvoxelo.model.checkpoint import load_checkpoint, set_inference

    config = load_config("paper")
    assert config.inference.motion_readout == "regression"
    path = tmp_path / "net.pt"
    save_checkpoint(path, build_model(config), step=3)
    before = load_checkpoint(path)

    def weights_kept():
        return all(torch.equal(before["model"][k], load_checkpoint(path)["model"][k]) for k in before["model"])

    set_inference(path, motion_readout="flow_fit", refine_passes=3, max_voxels=60000)
    after = load_checkpoint(path)
    assert after["config"]["inference"]["motion_readout"] == "flow_fit" and after["step"] == 3 and weights_kept()
    loaded = load_model(path).config
    assert loaded.inference.refine_passes == 3 and loaded.inference.max_voxels == 60000
    assert loaded.inference_preprocess().max_voxels == 60000 and loaded.preprocess.max_voxels == 40000
    assert load_model(path, config=config).config == config  # still weights of the paper config
    for bad, message in (
        ({"motion_readout": "mean"}, "inference settings"),
        ({"refine_passes": 0}, "inference.refine_passes"),
        ({"encoder_channels": [4, 8, 16, 16]}, "encoder_channels is not an inference setting"),
        ({"model.max_voxels": 9}, "model.max_voxels is not an inference setting"),
    ):
        with pytest.raises(ConfigError, match=message) as error:
            set_inference(path, **bad)
        assert "\n" not in str(error.value)
    assert weights_kept() and load_model(path).config.inference.refine_passes == 3


@pytest.mark.parametrize("scored", ["regression", "flow_fit"])
def test_losses_train_the_motion_they_score(sweeps, scored):
    from selfvoxelo.losses import SelfSupervisedLoss
    from selfvoxelo.training.objective_module import SelfSupervisedModel

    config = load_config("small")
    loss_config = config.loss.model_copy(
        update={"motion": scored, "range_alignment": False, "transformation_residual": False, "flow_supervision": False}
    )
    torch.manual_seed(0)
    model = SelfSupervisedModel(build_model(config), SelfSupervisedLoss(loss_config))
    prev = voxelize_sweeps(sweeps[:1], config.preprocess)
    curr = voxelize_sweeps(sweeps[1:], config.preprocess)
    model(prev, curr)["total"].backward()  # L_sr alone: only the scored motion can carry its gradient

    def touched(module):
        return any(p.grad is not None and p.grad.abs().sum() > 0 for p in module.parameters())

    assert touched(model.net.flow_heads) == (scored == "flow_fit")
    assert touched(model.net.regressor.head) == (scored == "regression")
    assert touched(model.net.encoder)


def test_set_inference_refuses_the_regression_head_of_a_net_trained_through_the_fit(tmp_path):
    from selfvoxelo.errors import ConfigError
    from selfvoxelo.model.checkpoint import load_checkpoint, set_inference

    config = load_config("small")  # its losses score the flow fit
    path = tmp_path / "net.pt"
    save_checkpoint(path, build_model(config))
    with pytest.raises(ConfigError, match="motion_readout must be flow_fit"):
        set_inference(path, motion_readout="regression")  # its regression head never learnt anything
    assert load_checkpoint(path)["config"]["inference"]["motion_readout"] == "flow_fit_planar"


def test_cell_weights_weigh_a_heads_cells_against_one_another(rng):
    """Cells given no weight do not pull the fit (here a third of them, 3 m off); weights alike, of
    any size, give the default fit, since each head's weights are normalised to its share."""
    R_true, t_true = motion([1.2, -0.3, 0.0, 0.0, 0.0, 0.04])
    flows, weights = [], []
    for cells in (300, 90):
        centres = torch.tensor(rng.uniform(-35, 35, (cells, 3))) * torch.tensor([1.0, 1.0, 0.05])
        previous = (centres - t_true) @ R_true  # R^T (x - t) for row points
        off = torch.arange(cells) % 3 == 0
        previous[off, 0] += 3.0
        flows.append(Flow(centres, torch.zeros(cells, dtype=torch.long), centres - previous))
        weights.append((~off).double())
    R, t = motion_from_flows(flows, 1, planar=True, cell_weights=weights)
    assert torch.allclose(R[0], R_true, atol=1e-9) and torch.allclose(t[0], t_true, atol=1e-9)
    alike = motion_from_flows(
        flows, 1, planar=True, cell_weights=[torch.full((len(f.flow),), 7.0).double() for f in flows]
    )
    plain = motion_from_flows(flows, 1, planar=True)
    assert all(torch.allclose(a, b, atol=1e-12) for a, b in zip(alike, plain))
    assert (plain[1][0] - t_true).norm() > 0.5
