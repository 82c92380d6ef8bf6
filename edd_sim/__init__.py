"""edd-sim: a SAPIEN scene generator and evaluator for the EDD framework.

The names in ``__all__`` are the public API, promised to stay; everything in the submodules
may change. They are imported on first use (PEP 562), so ``import edd_sim`` is quick and
loads neither torch nor SAPIEN::

    import edd_sim

    spec = edd_sim.get_spec("Home")
    frame = edd_sim.render(edd_sim.sample_scene(spec, seed=3))
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# public name -> the module that defines it (``module:attribute`` where the names differ)
_API = {
    "get_spec": "edd_sim.scene.spec",
    "sample_scene": "edd_sim.scene.sampling",
    "render": "edd_sim.scene.render",
    "generate": "edd_sim.data.generate",
    "load_dataset": "edd_sim.data.dataset",
    "export": "edd_sim.data.export",
    "decode_masks": "edd_sim.data.detections_io",
    "EddDataset": "learners.torch_data",
    "avalanche_benchmark": "learners.avalanche_benchmark",
    "RunConfig": "learners.protocol",
    "run_experiment": "learners.runner",
    "stress": "edd_sim.segmentation.stress",
    "probe_run": "edd_sim.probe.run",
    "record_run": "viz.rerun_blueprint",
    "register_envs": "edd_sim.sim",
    "ray_session": "edd_sim.data.cluster:session",
    "EddSimError": "edd_sim.errors",
}

__all__ = [*_API, "__version__"]


def __getattr__(name: str):
    if name not in _API:
        raise AttributeError(f"module 'edd_sim' has no attribute {name!r}")
    module, _, attribute = _API[name].partition(":")
    value = getattr(importlib.import_module(module), attribute or name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_API})
