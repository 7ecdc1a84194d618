"""The self-supervised objective L = w1 L_sr + w2 L_ra + w3 L_tr + w4 L_fs (paper Eq. 10), with the
ablation switches of Table 3: each term on or off, L_eu in place of L_sr, confidence on or off.

It reads only the two sweeps and the network's outputs: never a ground-truth pose. Where a pair
carries a teacher's motion (another odometry method's, training/teacher.py), that motion is the
target (R*, t*) of L_tr and L_fs in place of ICP's correction of the prediction.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ..config import LossConfig
from ..geometry.torch_ops import transform_points
from .correspondence import nearest_neighbors
from .flow_supervision import deep_flow_supervision_loss
from .range_alignment import range_alignment_loss
from .spherical_reprojection import euclidean_loss, spherical_reprojection_loss
from .transformation_residual import icp_residual, rectified_motion, transformation_residual_loss
from .uncertainty import UncertaintyWeight


@dataclass
class PairInputs:
    """One training pair as the losses see it: voxel means (the paper's P_{t-1}, P_t), the normals of
    P_t, the confidences of both sweeps' voxels, and the predicted motion x_t = R x_{t-1} + t."""

    points_prev: torch.Tensor  # [M, 3]
    points_curr: torch.Tensor  # [N, 3]
    normals_curr: torch.Tensor  # [N, 3]
    confidence_prev: torch.Tensor  # [M] in (0, 1)
    confidence_curr: torch.Tensor  # [N] in (0, 1)
    rotation: torch.Tensor  # [3, 3]
    translation: torch.Tensor  # [3]
    teacher: torch.Tensor | None = None  # [4, 4] the teacher's x_t = M x_{t-1}, or None


class SelfSupervisedLoss(nn.Module):
    def __init__(self, config: LossConfig | None = None):
        super().__init__()
        self.config = config or LossConfig()
        self.u_alpha = UncertaintyWeight()  # translation residual and flow (the paper shares alpha)
        self.u_beta = UncertaintyWeight()  # rotation residual

    def rectified(self, pair: PairInputs, moved: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(R*, t*): the pair's predicted motion corrected by point-to-plane ICP from where it puts
        P_{t-1} (`moved`, computed when not given): the target of L_tr and L_fs (paper Eq. 3, 8)."""
        cfg = self.config
        if moved is None:
            moved = transform_points(pair.rotation, pair.translation, pair.points_prev)
        residual = icp_residual(
            moved,
            pair.points_curr,
            pair.normals_curr,
            pair.confidence_prev if cfg.confidence else None,
            pair.confidence_curr if cfg.confidence else None,
            iterations=cfg.icp_iterations,
            max_distance=cfg.icp_max_distance,
            epsilon=cfg.epsilon,
        )
        return rectified_motion(pair.rotation, pair.translation, residual)

    def forward(self, pairs: list[PairInputs], flows: list | None = None) -> dict[str, torch.Tensor]:
        """Loss terms averaged over the pairs, their weighted sum under "total", the rectified motions
        (R*, t*) under "rectified_rotation" / "rectified_translation" and the uncertainty weights
        under "s_alpha" / "s_beta" (all detached)."""
        cfg = self.config
        terms: dict[str, list[torch.Tensor]] = {}
        R_stars, t_stars = [], []
        for pair in pairs:
            moved = transform_points(pair.rotation, pair.translation, pair.points_prev)
            match = nearest_neighbors(pair.points_curr, moved).to(moved.device)
            weights = None
            if cfg.confidence:
                weights = pair.confidence_curr * pair.confidence_prev[match]
            if cfg.euclidean:
                terms.setdefault("eu", []).append(euclidean_loss(pair.points_curr, moved, match, weights))
            elif cfg.spherical:
                terms.setdefault("sr", []).append(spherical_reprojection_loss(pair.points_curr, moved, match, weights))
            if cfg.range_alignment:
                w = weights if weights is not None else torch.ones_like(pair.points_curr[:, 0])
                # detached: L_ra trains the confidences only (its use in the paper); its range
                # residuals of nearest neighbours would pull the motion towards zero
                partners = moved.detach()
                terms.setdefault("ra", []).append(range_alignment_loss(pair.points_curr, partners, match, w, cfg.gamma))
            if cfg.transformation_residual or cfg.flow_supervision:
                if pair.teacher is None:
                    R_star, t_star = self.rectified(pair, moved)
                else:
                    R_star, t_star = pair.teacher[:3, :3].to(moved.dtype), pair.teacher[:3, 3].to(moved.dtype)
                R_stars.append(R_star)
                t_stars.append(t_star)
                if cfg.transformation_residual:
                    terms.setdefault("tr", []).append(
                        transformation_residual_loss(
                            pair.rotation,
                            pair.translation,
                            R_star,
                            t_star,
                            self.u_alpha,
                            self.u_beta,
                        )
                    )
        out = {name: torch.stack(values).mean() for name, values in terms.items()}
        if R_stars:
            out["rectified_rotation"], out["rectified_translation"] = torch.stack(R_stars), torch.stack(t_stars)
        if cfg.flow_supervision and flows and R_stars:
            out["fs"] = deep_flow_supervision_loss(
                flows, out["rectified_rotation"], out["rectified_translation"], cfg.flow_head_weights, self.u_alpha
            )
        weight = {"sr": cfg.w_sr, "eu": cfg.w_sr, "ra": cfg.w_ra, "tr": cfg.w_tr, "fs": cfg.w_fs}
        out["total"] = sum(weight[k] * v for k, v in out.items() if k in weight)
        # cloned: a detached parameter shares its storage, and the optimiser steps before the log reads it
        out["s_alpha"], out["s_beta"] = self.u_alpha.s.detach().clone(), self.u_beta.s.detach().clone()
        return out
