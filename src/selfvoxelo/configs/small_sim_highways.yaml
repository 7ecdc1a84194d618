# The recipe of the shipped model (docs/model_zoo.md): `small` trained at odometry's 24k-voxel cap,
# with L_tr's ICP given 12 Gauss-Newton steps within 3 m so that its targets reach a highway's
# 2-4 m steps, room in the one-cycle schedule for a long budget, and three passes at inference.
base: small
preprocess: {max_voxels: 24000}
loss: {icp_iterations: 12, icp_max_distance: 3.0}
train: {max_steps: 20000}
inference: {refine_passes: 3}
