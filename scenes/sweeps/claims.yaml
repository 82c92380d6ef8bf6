# The paper's claims with verdicts (issue 26; docs/claims.md): the demo's six runs and the eight
# continual-learning methods of docs/methods.md under the demo's recipe, plus EDD with replay under the
# paper's text recipe and under its released code's, on 3 independently rendered datasets x 5 folds.
# The seeds are fresh ones: no shipped figure, spec or recipe was made or tuned on 11, 12 or 13 (the demo
# and the methods page use 0, the recipe sweeps 1-4, the raters fit 28, the pretraining corpus 1000).
#   edd-sim sweep claims --data-seeds 11,12,13 --out out/sweeps/claims
#   edd-sim sweep claims --data-seeds 11,12,13 --out /shared/claims --address HEAD:6379   # a cluster
# Each seed is its own dataset (OUT/data-s<seed>: the demo's 600 images per paper domain at 256x144) and
# cache (OUT/cache-s<seed>); trials are named <run>_s<seed>. OUT/results.md pools the seeds: the method
# comparison, the ablations with the no-image floor and the noise-free ceiling, and the claims with their
# 95 % t-interval over the seeds, verdict and minimum detectable difference (learners/claims.py).
name: claims
data:
  generate: {per_domain: 600, seeds: [11, 12, 13], size: 256x144}
fixed:
  # the demo's setting (edd_sim/demo.py DemoConfig) with the paper's 5 folds
  folds: 5
  size: 128x72
  weights: sim
  freeze_blocks: 19
  workers: 1
  # the demo's recipe; the second grid block sets the paper's
  epochs: 30
  patience: 10
  lr: 0.0003
  min_delta: 0.0
  buffer: 300
grid:
  # the demo's six runs (edd_sim/demo.py RUNS) and the methods as docs/methods.md runs them (ER is edd-cl,
  # FT edd-ft, joint edd-joint; the others keep a 300-sample buffer where they keep one)
  - run:
      - {label: edd-cl, arch: dual, regime: cl, strategy: bbox, order: default}
      - {label: edd-sil-cl, arch: dual, regime: cl, strategy: silhouette, order: default}
      - {label: single-cl, arch: single, regime: cl, strategy: nodec, order: default}
      - {label: edd-ft, arch: dual, regime: ft, strategy: bbox, order: default}
      - {label: edd-joint, arch: dual, regime: joint, strategy: bbox, order: default}
      - {label: edd-cl-cup, arch: dual, regime: cl, strategy: bbox, order: complexity-up}
      - {label: derpp, method: derpp}
      - {label: ewc, method: ewc}
      - {label: lwf, method: lwf}
      - {label: duca, method: duca}
      - {label: darepp, method: darepp}
      - {label: fedlgr, method: fedlgr}
  # EDD with replay under the paper's text recipe (scenes/sweeps/recipes.yaml's text block: buffer 60,
  # min delta 0.003, lr 0.003, patience 15, up to 60 epochs) and its released code's (refill full, mix
  # domain, min delta 0.001; its other settings the text's)
  - run:
      - {label: edd-cl-text, regime: cl, epochs: 60, patience: 15, lr: 0.003, min_delta: 0.003, buffer: 60}
      - {label: edd-cl-code, regime: cl, epochs: 60, patience: 15, lr: 0.003, min_delta: 0.001, buffer: 60,
         method_options: {refill: full, mix: domain}}
resources: {cpu: 1, gpu: 0}
max_failures: 1
