"""Probe: a learnt variance per flow cell, and a flow fit weighted by its inverse (not kept).

The flow heads under-read the highway's motion: every cell must output a flow, and cells that
cannot see a motion along the road (ground, guard rails) guess one, shrunk towards what such a
street usually does, while the flow fit weighs them as much as a post. Here a small branch per
flow head (3x3 conv, BN, ReLU, 1x1 conv, as the head) predicts each cell's log variance s of its
horizontal flow error, trained by a Gaussian negative log-likelihood exp(-s) e^2 + s against the
flow that the ICP-rectified motion implies (L_fs's target, ten Gauss-Newton steps from the net's
reading: no ground truth), the network itself frozen in eval mode; odometry then weighs each cell
by exp(-s / temperature). `train` fits the branches, `bench` scores odometry with them (the
checkpoint's reading otherwise), `diagnose` compares one plain pass's fits with the ground truth
(a diagnosis: it reads the poses). Results are in docs/training_experiments.md.

    PYTHONPATH=src python scripts/flow_variance_probe.py train --data D --sequences 00 01 02 04 --steps 1500 --out heads.pt
    PYTHONPATH=src python scripts/flow_variance_probe.py bench --heads heads.pt --data D --sequences 01 --frames 0:300 --out OUT
    PYTHONPATH=src python scripts/flow_variance_probe.py diagnose --heads heads.pt --data D --sequences 01 00 [--backwards]
"""

from __future__ import annotations

import argparse
import sys
import time
import types
from pathlib import Path

import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from selfvoxelo.datasets import open_dataset  # noqa: E402
from selfvoxelo.errors import SelfVoxeLOError  # noqa: E402
from selfvoxelo.geometry import mirror_y  # noqa: E402
from selfvoxelo.losses import SelfSupervisedLoss  # noqa: E402
from selfvoxelo.losses.flow_supervision import ego_motion_flow  # noqa: E402
from selfvoxelo.model.checkpoint import load_model  # noqa: E402
from selfvoxelo.model.flow import head_body, occupied_cells  # noqa: E402
from selfvoxelo.model.flow_fit import motion_from_flows  # noqa: E402
from selfvoxelo.model.network import ENCODER_STRIDE, stack_pair  # noqa: E402
from selfvoxelo.odometry.network import SHIPPED_MODEL  # noqa: E402
from selfvoxelo.preprocess import voxelize_sweeps  # noqa: E402
from selfvoxelo.training.objective_module import pair_inputs  # noqa: E402


class VarianceHead(nn.Module):
    def __init__(self, c_in: int, hidden: int = 16):
        super().__init__()
        self.body = head_body(c_in, hidden, 1)  # a flow head's layers, one channel out
        nn.init.zeros_(self.body[-1].weight)
        nn.init.zeros_(self.body[-1].bias)

    def forward(self, stage_map, curr, stride):
        s_map = self.body(stage_map)
        H, W = s_map.shape[2:]
        cells, _ = occupied_cells(curr, stride, H, W)
        return s_map.reshape(-1)[cells]


def heads_for(net, hidden=16):
    cfg = net.config.model
    return nn.ModuleList([VarianceHead(cfg.trunk_channels[s], hidden) for s in net.flow_stages])


def strides(net):
    return [ENCODER_STRIDE * 2 ** (s + 1) for s in net.flow_stages]


def fit(net, flows, batch_size, log_vars=None, temperature=1.0):
    """The flow fit as the checkpoint's readout makes it (planar or not, its robust refits), each
    cell weighted by exp(-s / temperature) where log variances are given (relative to the head's
    largest s: only ratios count within a head)."""
    cfg = net.config.model
    weights = None if log_vars is None else [torch.exp((s.max() - s) / temperature) for s in log_vars]
    return motion_from_flows(
        flows,
        batch_size,
        planar=cfg.motion_readout == "flow_fit_planar",
        robust_m=cfg.flow_fit_robust_m,
        cell_weights=weights,
    )


def train(args):
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    net = load_model(args.checkpoint or SHIPPED_MODEL)
    net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    heads = heads_for(net)
    opt = torch.optim.AdamW(heads.parameters(), lr=args.lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=args.steps, pct_start=0.1)
    seqs = [open_dataset(args.data, s, ground_truth=False) for s in args.sequences]
    pre = net.config.preprocess.for_inference()
    objective = SelfSupervisedLoss(net.config.loss.model_copy(update={"icp_iterations": args.icp_iterations}))
    B = 2
    start = time.time()
    log = []
    for step in range(args.steps):
        prevs, currs = [], []
        for _ in range(B):
            seq = seqs[rng.integers(len(seqs))]
            gap = int(rng.integers(1, 3))
            t = int(rng.integers(gap, len(seq)))
            a, b = seq[t - gap], seq[t]
            if rng.random() < 0.5:
                a, b = b, a
            if rng.random() < 0.5:
                a, b = mirror_y(a), mirror_y(b)
            prevs.append(a)
            currs.append(b)
        prev, curr = voxelize_sweeps(prevs, pre), voxelize_sweeps(currs, pre)
        with torch.no_grad():
            both = net.encode(stack_pair(prev, curr))
            motion = net.regress(both.bev[:B], both.bev[B:])
            confidence = net.decoder(both.levels)
            flows = net.flows(motion, curr)
            R, t = fit(net, flows, B)
            n_prev = prev.features.shape[0]
            c_prev, c_curr = confidence[:n_prev], confidence[n_prev:]
            R_s, t_s = zip(*(objective.rectified(pair) for pair in pair_inputs(prev, curr, c_prev, c_curr, R, t)))
            R_s, t_s = torch.stack(R_s), torch.stack(t_s)
            errors = []
            for f in flows:
                target = ego_motion_flow(f.centres, R_s[f.batch_index], t_s[f.batch_index])
                errors.append((f.flow - target)[:, :2].square().sum(1))
        loss = 0.0
        for head, stride, s_map_in, e2 in zip(
            heads, strides(net), [motion.stage_maps[s] for s in net.flow_stages], errors
        ):
            s = head(s_map_in, curr, stride)
            loss = loss + (torch.exp(-s) * e2 + s).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        log.append(float(loss.detach()))
        if (step + 1) % 50 == 0:
            print(
                f"step {step + 1}: nll {np.mean(log[-50:]):.4f}, e2 mean {float(errors[0].mean()):.3f}, "
                f"{(time.time() - start) / (step + 1):.2f} s a step",
                flush=True,
            )
    torch.save({"heads": heads.state_dict(), "checkpoint": str(args.checkpoint or SHIPPED_MODEL)}, args.out)


def patched_net(heads_path, checkpoint=None, temperature=1.0, **reading):
    from selfvoxelo.model.network import reading_with

    state = torch.load(heads_path, weights_only=False)
    net = load_model(checkpoint or state["checkpoint"])
    net.eval()
    net = reading_with(net, **reading) if reading else net
    heads = heads_for(net)
    heads.load_state_dict(state["heads"])
    heads.eval()

    def read_motion(self, motion, curr):
        flows = self.flows(motion, curr)
        log_vars = [h(motion.stage_maps[s], curr, st) for h, s, st in zip(heads, self.flow_stages, strides(self))]
        return fit(self, flows, curr.batch_size, log_vars, temperature)

    net.read_motion = types.MethodType(read_motion, net)
    net.variance_heads = heads
    return net


def bench(args):
    from selfvoxelo.odometry.benchmark import run_benchmark

    torch.set_num_threads(2)
    reading = {} if not args.no_reverse else {"reverse_average": False}
    if args.passes:
        reading["refine_passes"] = args.passes
    net = patched_net(args.heads, args.checkpoint, args.temperature, **reading)
    results = run_benchmark(
        args.data, args.sequences, ["net"], args.out, method_options={"model": net}, frames=args.frames, progress=False
    )
    for seq, m in results["net"]["sequences"].items():
        print(seq, {k: m.get(k) for k in ("t_rel", "r_rel")})


@torch.no_grad()
def read_pair(net, prev, curr, temperature):
    """One plain pass over a pair of one-sweep VoxelBatches: (R, t) of the plain fit, then of the
    weighted one."""
    both = net.encode(stack_pair(prev, curr))
    motion = net.regress(both.bev[:1], both.bev[1:])
    flows = net.flows(motion, curr)
    log_vars = [
        h(motion.stage_maps[s], curr, st) for h, s, st in zip(net.variance_heads, net.flow_stages, strides(net))
    ]
    return (*fit(net, flows, 1), *fit(net, flows, 1, log_vars, temperature))


def diagnose(args):
    """One plain pass (no mirror, no backward reading) over every `every`-th pair, plain and weighted
    fit against the ground truth (a diagnosis: reads the poses)."""
    from selfvoxelo.geometry import inverse_pose

    torch.set_num_threads(2)
    net = patched_net(args.heads, args.checkpoint, args.temperature)
    pre = net.config.preprocess.for_inference()
    for name in args.sequences:
        seq = open_dataset(args.data, name)
        rows = []
        for t in range(1, len(seq), args.every):
            prev, curr = voxelize_sweeps([seq[t - 1]], pre), voxelize_sweeps([seq[t]], pre)
            if args.backwards:  # the pair read current sweep first: the net's t is then the forward step
                Rp, tp, Rw, tw = read_pair(net, curr, prev, args.temperature)
                tp, tw, Rp, Rw = -tp, -tw, Rp.transpose(1, 2), Rw.transpose(1, 2)  # roughly inverted
            else:
                Rp, tp, Rw, tw = read_pair(net, prev, curr, args.temperature)
            gt = inverse_pose(inverse_pose(seq.poses[t - 1]) @ seq.poses[t])
            yaw = lambda R: float(np.degrees(np.arctan2(R[1, 0], R[0, 0])))
            rows.append(
                (
                    gt[0, 3],
                    float(tp[0, 0]),
                    float(tw[0, 0]),
                    yaw(gt),
                    yaw(Rp[0].double().numpy()),
                    yaw(Rw[0].double().numpy()),
                )
            )
        a = np.array(rows)
        slope = lambda x, y: float((x * y).sum() / (x * x).sum())
        print(
            f"{name}: {len(a)} pairs; t_x slope plain {slope(a[:, 0], a[:, 1]):.3f}, weighted {slope(a[:, 0], a[:, 2]):.3f}; "
            f"t_x rms error plain {np.sqrt(np.mean((a[:, 1] - a[:, 0]) ** 2)):.3f} m, weighted {np.sqrt(np.mean((a[:, 2] - a[:, 0]) ** 2)):.3f}; "
            f"yaw slope plain {slope(a[:, 3], a[:, 4]):.3f}, weighted {slope(a[:, 3], a[:, 5]):.3f}; "
            f"yaw rms error plain {np.sqrt(np.mean((a[:, 4] - a[:, 3]) ** 2)):.3f} deg, weighted {np.sqrt(np.mean((a[:, 5] - a[:, 3]) ** 2)):.3f}"
        )


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    commands = {name: sub.add_parser(name) for name in ("train", "bench", "diagnose")}
    for name, c in commands.items():
        c.add_argument("--data", required=True)
        c.add_argument("--sequences", nargs="+", required=True)
        c.add_argument("--checkpoint", help="the frozen net (default: the shipped model)")
        if name != "train":
            c.add_argument("--heads", required=True, help="the variance branches `train` wrote")
            c.add_argument("--temperature", type=float, default=1.0, help="cells weigh exp(-s / this)")
    t, b, d = commands.values()
    t.add_argument("--steps", type=int, default=1500)
    t.add_argument("--lr", type=float, default=3e-3)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--icp-iterations", type=int, default=10)
    t.add_argument("--out", required=True)
    b.add_argument("--frames")
    b.add_argument("--no-reverse", action="store_true", help="read without model.reverse_average")
    b.add_argument("--passes", type=int, help="model.refine_passes instead of the checkpoint's")
    b.add_argument("--out", required=True)
    d.add_argument("--every", type=int, default=30)
    d.add_argument("--backwards", action="store_true", help="read each pair current sweep first")
    args = p.parse_args()
    try:
        {"train": train, "bench": bench, "diagnose": diagnose}[args.cmd](args)
    except SelfVoxeLOError as error:
        sys.exit(f"error: {error}")


if __name__ == "__main__":
    main()
