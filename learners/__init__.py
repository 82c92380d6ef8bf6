"""EDD's continual learner: the run config and folds (:mod:`learners.protocol`), the run loop
(:mod:`learners.runner`), finished runs (:mod:`learners.evaluation`), the methods registry
(:mod:`learners.methods`) and the networks. Imports nothing on its own; the names promised to
stay are those re-exported by :mod:`edd_sim` (``RunConfig``, ``run_experiment``)."""
