# The shipped model's recipe taught by a teacher trajectory (`train --teacher`, docs/model_zoo.md):
# `small_sim_highways` fine-tuned on pairs 1, 2, 5 and 10 sweeps apart (10, 5, 2 and 1 Hz), their
# targets the teacher's motions, so that one plain reading gives the motion and reaches metres a step.
base: small_sim_highways
train:
  gaps: [1, 2, 5, 10]
inference:
  refine_passes: 1
  mirror_average: false
  reverse_average: false
