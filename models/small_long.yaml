# The training config of the model shipped until the thirty-fourth session (README, "The shipped
# model"; its bytes are in git history) and of the training benchmark's 85-minute run: `small`
# with room in the one-cycle schedule for a long --minutes budget (train.max_steps caps the plan).
base: small
train:
  max_steps: 20000
  # Trained before training measured a net's own yaw: measured since (+0.049 deg a frame on its
  # training towns), taking it off made town 03 and held-out town 00 worse (11.53 -> 13.04 and
  # 19.17 -> 31.85 %; docs/training_experiments.md), so that checkpoint kept 0 and its
  # recipe does not measure it. Through two passes it measures +0.025, and taking that off is
  # worse again (town 03 6.92 -> 13.27 %, held-out 00 11.59 -> 16.12 %).
  own_bias_pairs: 0
# model.refine_passes is small's 2 (read at inference only): that checkpoint, scored with one
# pass until the twentieth session, reads town 03 at 6.92 % with two against 11.54 with one.
