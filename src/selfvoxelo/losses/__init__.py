"""Self-supervised losses of the paper: L_sr (and L_eu), L_ra, L_tr, L_fs, uncertainty weights."""

from ..config import LossConfig
from .correspondence import nearest_neighbors
from .flow_supervision import deep_flow_supervision_loss, ego_motion_flow
from .objective import PairInputs, SelfSupervisedLoss
from .range_alignment import range_alignment_loss
from .spherical_reprojection import euclidean_loss, spherical_reprojection_loss
from .transformation_residual import icp_residual, rectified_motion, transformation_residual_loss
from .uncertainty import UncertaintyWeight

__all__ = [
    "LossConfig",
    "PairInputs",
    "SelfSupervisedLoss",
    "UncertaintyWeight",
    "deep_flow_supervision_loss",
    "ego_motion_flow",
    "euclidean_loss",
    "icp_residual",
    "nearest_neighbors",
    "range_alignment_loss",
    "rectified_motion",
    "spherical_reprojection_loss",
    "transformation_residual_loss",
]
