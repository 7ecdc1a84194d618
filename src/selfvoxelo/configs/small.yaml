# A light model that trains on a 2-core CPU in minutes: 0.2 x 0.2 x 0.4 m voxels over the paper's
# extent (a 704 x 384 x 20 grid), at most 16k voxels in training and 24k in odometry, an 8-16-32-32
# encoder with one SubM conv per level, a 32-64-128 regression trunk. Additions not in the paper:
# voxel features also carry each mean point's offset from its cell centre (a small net sees
# sub-voxel motion early), and the trunk gets each BEV cell's x, y (rotation is a displacement
# growing with distance, which global pooling cannot place). The motion is read from a rigid fit to
# the flow heads rather than from the regression head (model/flow_fit.py: with the same weights,
# t_rel 46 % -> 18 % on a held-out simulated town), restricted to a yaw and a translation for
# odometry, and the losses score that fit; training shifts the current sweep sideways and mirrors
# half the pairs, so that the net sees sideways flow, which forward drives never show it
# (docs/training_experiments.md). Keys left out take the paper's values.
name: small
preprocess:
  voxel_size: [0.2, 0.2, 0.4]
  max_voxels: 16000
  # Odometry keeps up to 24k voxels of a sweep (inference only; training keeps 16k, for its speed).
  # A sweep fills 14-26k cells of this grid, and the nearest 16k reach only 21-32 m from the sensor,
  # two thirds of them ground: what lies beyond (walls, poles, guard rails) fixes the motion. The
  # shipped model's town 03 went 5.51 -> 2.63 % with 24k and 2.83 with 32k, at about the same time a
  # frame in town with 24k (docs/training_experiments.md).
  inference_max_voxels: 24000
model:
  voxel_offsets: true
  bev_coordinates: true
  encoder_channels: [8, 16, 32, 32]
  encoder_blocks: 1
  bev_channels: 32
  trunk_channels: [32, 64, 128]
  trunk_blocks: 1
  flow_stages: [0, 1]
  flow_head_channels: 16
  fc_channels: 128
  motion_readout: flow_fit_planar
  # Two passes over each pair at inference, the second from the previous sweep moved by the first's
  # motion: a net that reads 0.75-0.8 of a yaw reads most of the rest. With the own yaw measured
  # through both passes and taken off after them, every checkpoint-and-town pair of two seeds we
  # scored did better than with one pass (docs/training_experiments.md); a pass costs one more
  # encoding of a sweep.
  refine_passes: 2
  # The flow fit reweighted by a Cauchy loss at 0.4 m (inference only): the shipped model's cells on
  # moving cars or badly guessed count less; town 03 6.92 -> 6.82 %, held-out urban 11.59 -> 10.55,
  # held-out highway 76.13 -> 73.97 (docs/training_experiments.md), for ~3 ms a frame.
  flow_fit_robust_m: 0.4
  # Each pair read as it is and mirrored (its voxels y -> -y, one batch), the two motions averaged,
  # the mirrored one mirrored back, at every pass (inference only): the net's own yaw cancels and
  # its readings' noise partly does; town 03 6.82 -> 5.51 %, at 1.7 times the encoder's time.
  mirror_average: true
  # And each pair read backwards too, the inverse of that motion joining the mean (inference only):
  # what the net reads whatever it sees (0.2 m forward on a highway's standstill, an own yaw) cancels,
  # for one more regression a pass (about 25 ms). Town 03 2.63 -> 2.06 %, held-out urban 3.34 ->
  # 2.69, but the held-out highway 38.58 -> 56.55: there the cancelled bias had made up some of a
  # forward motion the net reads short (docs/training_experiments.md).
  reverse_average: true
loss:
  motion: flow_fit
train:
  relative_shift_m: [0.0, 1.0]
  mirror_pairs: 0.5
