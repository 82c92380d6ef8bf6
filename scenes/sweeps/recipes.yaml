# The paper's text vs its released code (issue 27; docs/paper-text-vs-code.md): EDD with replay
# under the text's recipe, the released code's (its three differences together), each difference
# alone, and the demo's recipe. The shipped sim-pretrained encoder with all 19 blocks frozen (the
# head and LayerNorms train), 2 folds, 128x72, the first 300 images of each paper domain.
#   - text: buffer 60 downsampled from what it kept (refill kept), the replay mix drawn every epoch
#     (mix epoch), early stopping with min delta 0.003, patience 15, up to 60 epochs, lr 0.003;
#   - code: every past domain's quota re-drawn from its whole training set (refill full), the mix
#     drawn once per domain (mix domain), min delta 0.001; its other settings the text's (its
#     shipped experiment file sets a buffer of 120 for an ablation; not used here);
#   - demo: edd_sim/demo.py's recipe (buffer 300, lr 0.0003, up to 30 epochs, patience 10, min delta 0).
# Both readings restore the best weights when patience runs out and at the last epoch.
# One dataset per seed (the demo's seed 0 and two fresh ones), one sweep each (6 trials; the
# per-dataset tables in OUT/results.md and gap.csv, pooled by scripts/recipe_table.py):
#   edd-sim generate --out out/data-s3 --per-domain 300 --seed 3 --workers 2
#   edd-sim sweep recipes --data out/data-s3 --out out/sweeps/recipes-s3
#   python scripts/recipe_table.py out/sweeps/recipes-s0 out/sweeps/recipes-s3 out/sweeps/recipes-s4
name: recipes
data:
  generate: {per_domain: 300, seed: 3, size: 256x144}
fixed:
  per_domain: 300
  folds: 2
  size: 128x72
  weights: sim
  freeze_blocks: 19
  workers: 1
  # the trials share the images, views and frozen trunk's outputs (keyed: a sweep on another dataset
  # recomputes them; run one sweep of this spec at a time)
  cache: out/cache/recipes
grid:
  recipe:
    - {label: text, regime: cl}
    - {label: code, regime: cl, min_delta: 0.001, method_options: {refill: full, mix: domain}}
    - {label: refill-full, regime: cl, method_options: {refill: full}}
    - {label: mix-domain, regime: cl, method_options: {mix: domain}}
    - {label: min-delta-0.001, regime: cl, min_delta: 0.001}
    - {label: demo, regime: cl, lr: 0.0003, epochs: 30, patience: 10, min_delta: 0.0, buffer: 300}
resources: {cpu: 1, gpu: 0}
max_failures: 1
