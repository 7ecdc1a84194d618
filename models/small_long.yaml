# The shipped model's training config (README, "The shipped model"): `small` with room in the
# one-cycle schedule for a long --minutes budget (train.max_steps caps the budget's plan).
base: small
train:
  max_steps: 20000
