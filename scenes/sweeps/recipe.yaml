# The training recipe at a size this machine affords (issue 10): the shipped sim-pretrained encoder
# frozen (all 19 blocks: the head and LayerNorms train), 600 rendered images per paper domain,
# 2 folds, 128x72. It separates what the recipe costs from what the features carry:
#   - the demo's recipe (the paper's early stopping: min delta 0.003 on the [0, 1]-scaled MSE, about a
#     tenth of the loss, so later domains keep their first epoch's weights) vs min delta 0;
#   - joint training, the upper bound of continual learning, with both;
#   - ER with a larger buffer and a lower learning rate (less forgetting).
# Render a dataset with a seed of its own, then run it (5 trials at a time on 2 cores: ~15 min):
#   edd-sim generate --out out/data-s2 --per-domain 600 --seed 2 --workers 2
#   edd-sim sweep recipe --data out/data-s2 --out out/sweeps/recipe-s2
name: recipe
data:
  generate: {per_domain: 600, seed: 2, size: 256x144}
fixed:
  per_domain: 600
  folds: 2
  epochs: 15
  patience: 5
  size: 128x72
  weights: sim
  freeze_blocks: 19
  workers: 1
grid:
  recipe:
    - {label: cl-paper-stop, regime: cl}
    - {label: cl-min-delta-0, regime: cl, min_delta: 0.0}
    - {label: joint-paper-stop, regime: joint}
    - {label: joint-min-delta-0, regime: joint, min_delta: 0.0}
    - {label: cl-buffer300, regime: cl, min_delta: 0.0, buffer: 300}
    - {label: cl-buffer300-lr3e-4, regime: cl, min_delta: 0.0, buffer: 300, lr: 0.0003, epochs: 30, patience: 10}
resources: {cpu: 1, gpu: 0}
max_failures: 1
