"""selfvoxelo: self-supervised LiDAR odometry with voxel-based sparse 3D networks."""

__version__ = "0.1.0"
