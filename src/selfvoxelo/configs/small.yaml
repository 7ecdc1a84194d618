# A light model that trains on a 2-core CPU in minutes: 0.2 x 0.2 x 0.4 m voxels over the paper's
# extent (a 704 x 384 x 20 grid), at most 16k voxels a sweep in training, an 8-16-32-32 encoder with
# one SubM conv per level, a 32-64-128 regression trunk. Keys left out take the paper's values.
# What is not in the paper, and why, is in docs/findings.md.
name: small
preprocess:
  voxel_size: [0.2, 0.2, 0.4]
  max_voxels: 16000
model:
  voxel_offsets: true      # a small net sees sub-voxel motion early
  bev_coordinates: true    # a rotation is a displacement growing with distance: the trunk sees where
  encoder_channels: [8, 16, 32, 32]
  encoder_blocks: 1
  bev_channels: 32
  trunk_channels: [32, 64, 128]
  trunk_blocks: 1
  flow_stages: [0, 1]
  flow_head_channels: 16
  fc_channels: 128
loss:
  motion: flow_fit         # the losses score the rigid fit to the flow heads, which odometry reads
train:
  relative_shift_m: [0.0, 1.0]   # sideways motion, so that the flow heads learn to see it
  mirror_pairs: 0.5
inference:
  motion_readout: flow_fit_planar  # a yaw and a translation fitted to the flow heads
  flow_fit_robust_m: 0.4
  refine_passes: 2
  mirror_average: true
  reverse_average: true
  max_voxels: 24000        # odometry keeps more of a sweep than training: the far structure fixes the motion
