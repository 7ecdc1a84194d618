# The shipped model's training config (README, "The shipped model"): `small` with room in the
# one-cycle schedule for a long --minutes budget (train.max_steps caps the budget's plan).
base: small
train:
  max_steps: 20000
  # Trained before training measured a net's own yaw: measured since (+0.049 deg a frame on its
  # training towns), taking it off made town 03 and held-out town 00 worse (11.53 -> 13.04 and
  # 19.17 -> 31.85 %; docs/training_experiments.md), so the shipped checkpoint keeps 0 and its
  # recipe does not measure it.
  own_bias_pairs: 0
model:
  refine_passes: 1  # as it was trained and scored (small's default is now 2)
