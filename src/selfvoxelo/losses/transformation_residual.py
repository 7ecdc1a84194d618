"""L_tr, the transformation residual loss (paper Eq. 3, 4, 8).

A few Gauss-Newton steps of point-to-plane ICP, without gradient, align P'_t (P_{t-1} moved by
the prediction) to P_t and give the residual motion (dR, dt). Each point of P'_t is matched to its
nearest x_t^i in P_t, whose normal gives the plane, and weighted by M_ij / max M + epsilon (Eq. 8),
so low-confidence matches (moving objects) barely pull. Matching from the moving cloud into the
fixed P_t is classic point-to-plane ICP and lets one k-d tree of P_t serve every iteration. The
rectified motion t* = dR t_pred + dt, R* = dR R_pred is the target:
L_tr = u_alpha(|t* - t_pred|^2) + u_beta(|R* - R_pred|_F^2) with stopped gradients.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..geometry.torch_ops import so3_exp
from .correspondence import NeighborIndex
from .uncertainty import UncertaintyWeight


@dataclass
class IcpResidual:
    rotation: torch.Tensor  # dR [3, 3]
    translation: torch.Tensor  # dt [3]
    inliers: int


@torch.no_grad()
def icp_residual(
    moved: torch.Tensor,
    target: torch.Tensor,
    target_normals: torch.Tensor,
    confidence_moved: torch.Tensor | None = None,
    confidence_target: torch.Tensor | None = None,
    iterations: int = 5,
    max_distance: float = 1.0,
    epsilon: float = 0.1,
    damping: float = 1e-6,
) -> IcpResidual:
    """Residual (dR, dt) with target ~ dR moved + dt, by weighted point-to-plane Gauss-Newton.

    moved [M, 3] = P'_t with confidences m'; target [N, 3] = P_t with unit normals (zero rows are
    skipped) and confidences m. Matches farther than `max_distance` are left out.
    """
    src = moved.detach().double()
    dst = target.detach().double()
    normals = target_normals.detach().double()
    has_normal = normals.norm(dim=1) > 0.5
    index = NeighborIndex(target)
    eye = torch.eye(6, dtype=torch.float64, device=src.device)
    R = torch.eye(3, dtype=torch.float64, device=src.device)
    t = torch.zeros(3, dtype=torch.float64, device=src.device)
    inliers = 0
    for _ in range(iterations):
        current = src @ R.T.contiguous() + t  # a transposed 3x3 float64 operand takes a ~50x slower matmul path
        match, found = index.query(current, within=max_distance)
        diff = current - dst[match]
        valid = found & has_normal[match]
        inliers = int(valid.sum())
        if inliers < 6:
            break
        q, n = current[valid], normals[match[valid]]
        w = torch.ones(inliers, dtype=torch.float64, device=src.device)
        if confidence_moved is not None and confidence_target is not None:
            pair = confidence_moved.detach().double()[valid] * confidence_target.detach().double()[match[valid]]
            w = pair / pair.max().clamp_min(1e-12) + epsilon
        residual = (diff[valid] * n).sum(dim=1)
        J = torch.cat([torch.cross(q, n, dim=1), n], dim=1)  # d r / d(omega, dt) for q -> q + omega x q + dt
        H = (J * w[:, None]).T @ J + damping * eye
        step = -torch.linalg.solve(H, (J * w[:, None]).T @ residual)
        dR = so3_exp(step[:3])
        R, t = dR @ R, dR @ t + step[3:]
        if step.norm() < 1e-7:
            break
    return IcpResidual(R.to(moved.dtype), t.to(moved.dtype), inliers)


def rectified_motion(
    R_pred: torch.Tensor, t_pred: torch.Tensor, residual: IcpResidual
) -> tuple[torch.Tensor, torch.Tensor]:
    """(R*, t*) = (dR R_pred, dR t_pred + dt), detached: they are targets (paper Eq. 3)."""
    dR, dt = residual.rotation.to(R_pred), residual.translation.to(t_pred)
    return (dR @ R_pred).detach(), (dR @ t_pred + dt).detach()


def transformation_residual_loss(
    R_pred: torch.Tensor,
    t_pred: torch.Tensor,
    R_star: torch.Tensor,
    t_star: torch.Tensor,
    u_alpha: UncertaintyWeight,
    u_beta: UncertaintyWeight,
) -> torch.Tensor:
    """u_alpha(|t* - t_pred|^2) + u_beta(|R* - R_pred|_F^2), batched over leading dimensions and averaged."""
    translation = (t_star - t_pred).square().sum(dim=-1).mean()
    rotation = (R_star - R_pred).square().sum(dim=(-2, -1)).mean()
    return u_alpha(translation) + u_beta(rotation)
