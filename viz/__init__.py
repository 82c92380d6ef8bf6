"""Visualisation: Rerun recordings of datasets and runs, static report plots.

- :mod:`viz.rerun_log`: ``log_dataset`` (entity paths documented there);
- :mod:`viz.rerun_run`: ``read_run``, ``log_run``;
- :mod:`viz.rerun_blueprint`: the blueprints, ``new_recording``, ``read_recording``;
- :mod:`viz.plots`: matplotlib PNGs (training curves, R heat map, robustness curves,
  scene contact sheet);
- :mod:`viz.contact_sheet`: RGB + mask overlays;
- :mod:`viz.screenshot`: headless viewer screenshots;
- :mod:`viz.cli`: ``edd-sim view DATA|RUN [--save FILE.rrd] [--web]``.
"""
