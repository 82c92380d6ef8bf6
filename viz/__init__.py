"""Visualisation: Rerun recordings of datasets and runs, static report plots.

- :mod:`viz.rerun_log`: ``log_dataset``, ``log_run``, the blueprints, ``read_recording``
  (entity paths documented there);
- :mod:`viz.plots`: matplotlib PNGs (training curves, R heat map, robustness curves,
  scene contact sheet);
- :mod:`viz.contact_sheet`: RGB + mask overlays;
- :mod:`viz.screenshot`: headless viewer screenshots;
- :mod:`viz.cli`: ``edd-sim view DATA|RUN [--save FILE.rrd] [--web]``.
"""
