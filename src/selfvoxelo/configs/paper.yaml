# The paper's sizes (SelfVoxeLO, CoRL 2020, Sec. 3): 0.1 x 0.1 x 0.2 m voxels over a 1408 x 768 x 40
# grid, a SECOND-style 16-32-64-64 encoder with three stride-2 convs, a ResNet regression trunk.
name: paper
preprocess:
  range_rows: 64
  range_cols: 1024
  fov_up_deg: 3.0
  fov_down_deg: -25.0
  normal_reach: 2
  normal_max_gap_m: 1.0
  normal_max_gap_rel: 0.1
  voxel_size: [0.1, 0.1, 0.2]
  extent_min: [-70.4, -38.4, -3.0]
  extent_max: [70.4, 38.4, 5.0]
  max_voxels: 40000
model:
  sparse_backend: torch
  input_scale_m: 10.0
  voxel_offsets: false
  bev_coordinates: false
  encoder_channels: [16, 32, 64, 64]
  encoder_blocks: 2
  bev_channels: 64
  trunk_channels: [64, 128, 256]
  trunk_blocks: 1
  flow_stages: [0, 1]
  flow_head_channels: 32
  fc_channels: 256
inference:
  motion_readout: regression
  refine_passes: 1
