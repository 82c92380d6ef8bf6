"""``edd-sim generate --backend ray``: the scenes of a dataset as Ray tasks.

Each scene is one task running :func:`edd_sim.data.scene_jobs.scene_files` (the function the local
workers run) and returning the scene's bytes; the driver writes them with
:func:`edd_sim.data.scene_jobs.write_scene` (atomically, the sidecar last) as they arrive, and
:func:`edd_sim.data.generate.generate` writes the manifest and the CSVs once at the end. So the
dataset is the local backend's byte for byte, nothing depends on a filesystem shared with the
workers, and a killed driver leaves only whole scenes: running the command again renders
the rest.

Ray does the rest: one CPU per task (placement and accounting), the worker processes stay
up between tasks so each keeps its SAPIEN renderer warm (the module-level renderer of
:mod:`edd_sim.data.generate`), and a task whose worker dies (killed, out of memory, a lost node)
is run again up to ``MAX_RETRIES`` times. A task that raises (a scene that cannot be sampled)
is not retried: the run stops with its message.
"""

from __future__ import annotations

from pathlib import Path

from edd_sim.data.scene_jobs import GenerateError, Job, image_name, scene_files, write_scene
from edd_sim.data.cluster import ClusterError, session

MAX_RETRIES = 3  # re-runs of a scene whose worker process died
CPUS_PER_SCENE = 1
# Mesa's software renderer starts a thread per core in every process; one CPU per task gets one thread.
RUNTIME_ENV = {"env_vars": {"LP_NUM_THREADS": str(CPUS_PER_SCENE)}}


def _scene(job: Job) -> dict[str, bytes]:
    return scene_files(job)


def run_jobs(todo: list[Job], workers: int, *, bar, address: str | None = None) -> None:
    """Render ``todo`` on the Ray cluster at ``address`` (None: a local Ray of ``workers`` CPUs), writing
    each scene as it arrives; ``bar.update()`` per written scene."""
    if not todo:
        return
    with session(address, num_cpus=workers) as ray:
        task = ray.remote(num_cpus=CPUS_PER_SCENE, max_retries=MAX_RETRIES, retry_exceptions=False,
                          runtime_env=RUNTIME_ENV)(_scene)
        pending = {task.remote(job): job for job in todo}
        try:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=min(len(pending), 8), timeout=1.0)
                for ref in done:
                    job = pending.pop(ref)
                    write_scene(Path(job.folder), image_name(job.domain, job.index), _result(ray, ref, job))
                    bar.update()
        except BaseException:
            for ref in pending:  # Ctrl-C or a failed scene: stop the rest now
                ray.cancel(ref, force=True)
            raise


def _result(ray, ref, job: Job) -> dict[str, bytes]:
    name = image_name(job.domain, job.index)
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as exc:  # the task raised: the scene's own error, in one line
        cause = exc.cause
        if isinstance(cause, GenerateError):
            raise cause from None
        raise ClusterError(f"scene {name} failed on Ray: {type(cause).__name__}: {cause}") from None
    except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError, ray.exceptions.ObjectLostError) as exc:
        raise ClusterError(f"scene {name}: its worker was lost {MAX_RETRIES + 1} times "
                           f"({type(exc).__name__}); finished scenes are kept: run the command again") from None
