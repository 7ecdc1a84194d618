# The shipped model's training config, used for all three of its stages (README, "The shipped
# model"): `small` with L_tr's ICP given 12 Gauss-Newton steps within 3 m, so that its targets
# reach a highway's 2-4 m steps; training at odometry's 24k-voxel cap, since at 16k a highway
# sweep's voxel means stop at 21-32 m and L_tr's targets collapse towards standstill; room in the
# one-cycle schedule for a long budget (train.max_steps caps the budget's plan); and no own yaw
# measured, as for the model shipped before (each pair is read mirrored, where it cancels).
base: small
preprocess: {max_voxels: 24000}
loss: {icp_iterations: 12, icp_max_distance: 3.0}
train: {max_steps: 20000, own_bias_pairs: 0}
# model.refine_passes is set to 3 in the shipped checkpoint (read at inference only).
