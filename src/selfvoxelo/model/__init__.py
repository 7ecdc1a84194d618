"""The SelfVoxeLO network: sparse voxel encoder, ego-motion regression, confidence decoder, flow heads."""

from .checkpoint import build_model, load_checkpoint, load_model, save_checkpoint
from .encoder import Encoding, VoxelEncoder
from .flow import Flow
from .network import NetOutput, SelfVoxeLONet, stack_pair
from .regression import Motion

__all__ = [
    "Encoding",
    "Flow",
    "Motion",
    "NetOutput",
    "SelfVoxeLONet",
    "VoxelEncoder",
    "build_model",
    "load_checkpoint",
    "load_model",
    "save_checkpoint",
    "stack_pair",
]
