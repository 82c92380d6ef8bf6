# Every condition of the paper's ablation tables (its Tables: training regimes, decomposition strategies,
# domain orders), under two recipes, on a dataset no other shipped figure uses (seed 61), for the calibration
# table of docs/calibration.md (learners/calibration.py):
#   edd-sim sweep calibration --out out/sweeps/calibration
#   edd-sim sweep calibration --out out/sweeps/calibration --only 'demo_*'   # one recipe's trials
#   python -m learners.calibration out/sweeps/calibration                      # OUT/calibration.json
# A third recipe, `full`, fine-tunes every block (as the paper does, from the sim start) and runs for the single
# branch only: whether a full-image branch leaves the floor once all of its encoder trains (docs/calibration.md,
# "What the frozen features carry"). It is one trial, run alone on two threads (`--only 'full_*'`).
# Trials are named <recipe>_<run>_s<seed> (demo_edd-cl_s61). The paper's "no decomposition" control is
# its single full-image branch (strategy nodec: the dual network takes two views, nodec makes one), so
# single-cl is both the single-branch row and the no-decomposition row (the paper reports 0.79 for both).
#
# What differs from the paper in the paper-like recipe: the encoders start from the shipped sim-pretrained
# MobileNetV2 (weights: sim, pretrained on rendered scenes) instead of ImageNet, and the first 14 of its 19
# blocks stay frozen (their outputs cached once per fold) where the paper fine-tunes all of them; the data
# are 200 rendered images per domain instead of MannersDB+/OfficeDB. Its training size (144x256), its
# optimisation (Adam lr 0.003 with linear warm-up over the first 5 % of each domain's steps, up to 60
# epochs, patience 15, min delta 0.003), its replay buffer (60) and its 5 folds are the paper text's.
name: calibration
data:
  generate: {per_domain: 200, seeds: [61], size: 256x144}
fixed:
  folds: 5
  weights: sim
  workers: 1
grid:
  - recipe:
      # the demo's recipe (edd_sim/demo.py DemoConfig; scenes/sweeps/claims.yaml's fixed block)
      - {label: demo, size: 128x72, freeze_blocks: 19, epochs: 30, patience: 10, lr: 0.0003, min_delta: 0.0,
         buffer: 300}
      # the paper text's optimisation at its training size, the last 5 blocks fine-tuned
      - {label: paper, size: 256x144, freeze_blocks: 14, epochs: 60, patience: 15, lr: 0.003, warmup: 0.05,
         min_delta: 0.003, buffer: 60}
    run:
      # training regimes: dual / single branch x CL (replay) / FT (no replay) / joint
      - {label: edd-cl, arch: dual, regime: cl, strategy: bbox, order: default}
      - {label: edd-ft, arch: dual, regime: ft, strategy: bbox, order: default}
      - {label: edd-joint, arch: dual, regime: joint, strategy: bbox, order: default}
      - {label: single-cl, arch: single, regime: cl, strategy: nodec, order: default}
      - {label: single-ft, arch: single, regime: ft, strategy: nodec, order: default}
      - {label: single-joint, arch: single, regime: joint, strategy: nodec, order: default}
      # decompositions (bbox is edd-cl, no decomposition single-cl)
      - {label: edd-sil-cl, arch: dual, regime: cl, strategy: silhouette, order: default}
      - {label: edd-close-cl, arch: dual, regime: cl, strategy: closeup, order: default}
      # domain orders (Default is edd-cl)
      - {label: edd-cl-cup, arch: dual, regime: cl, strategy: bbox, order: complexity-up}
      - {label: edd-cl-cdown, arch: dual, regime: cl, strategy: bbox, order: complexity-down}
      - {label: edd-cl-cona, arch: dual, regime: cl, strategy: bbox, order: contrast-a}
      - {label: edd-cl-conb, arch: dual, regime: cl, strategy: bbox, order: contrast-b}
  - recipe:
      # the paper text's optimisation at its training size, every block fine-tuned (2 threads: one trial alone)
      - {label: full, size: 256x144, freeze_blocks: 0, epochs: 60, patience: 15, lr: 0.003, warmup: 0.05,
         min_delta: 0.003, buffer: 60, threads: 2}
    run:
      - {label: single-cl, arch: single, regime: cl, strategy: nodec, order: default}
resources: {cpu: 1, gpu: 0}
max_failures: 1
