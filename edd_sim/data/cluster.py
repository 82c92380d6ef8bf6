"""Connecting to Ray: a local Ray on this machine (loopback only) or a running cluster.

With no address, :func:`session` starts a new local Ray (never one it finds on the machine: Ray's
``address="local"``) with the given CPUs, no dashboard, and every server on the loopback interface:
Ray picks the node's IP from the first outside route
on Linux and binds its gRPC servers (GCS, raylet, object manager, workers) to it; with
``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` in the environment before Ray is imported, it uses
127.0.0.1 as it does on macOS and Windows (a single-node Ray that nothing else can join).
The node's address is checked after start-up and the session refused if it is not loopback.

With an address (``HOST:PORT`` of a head node started with ``ray start --head``, ``auto``
for the cluster this machine belongs to, or ``ray://HOST:PORT`` for Ray Client) a TCP
connection is tried first with a short timeout: an unreachable address is one line, not
Ray's minutes of retries.

A Ray session already open in this process (a test, a benchmark, a notebook, ``edd-sim
sweep``'s own) is used as it is and left open.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import os
import socket
from edd_sim.errors import EddSimError

LOCAL_ONLY = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"  # "0": Ray's single-node mode, loopback only
CONNECT_TIMEOUT_S = 5.0
INSTALL = 'pip install -e ".[ray]"'


class ClusterError(EddSimError):
    """Ray missing, an unreachable address, a local Ray that would listen beyond this machine, or work that
    Ray could not finish (a task that failed, a worker lost more often than retries allow): one line."""


def import_ray(address: str | None = None):
    """The ``ray`` module; with no ``address`` (a local Ray) the loopback-only mode is set first."""
    if address is None and LOCAL_ONLY not in os.environ:
        os.environ[LOCAL_ONLY] = "0"  # read when Ray is first imported, and by the processes it starts
    try:
        import ray
    except ImportError:
        raise ClusterError(f"--backend ray needs Ray, which is not installed: {INSTALL}") from None
    return ray


def _host_port(address: str) -> tuple[str, int] | None:
    """(host, port) to try for ``address``; None for ``auto`` (Ray finds the cluster itself)."""
    if address == "auto":
        return None
    text = address.removeprefix("ray://")
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ClusterError(f"--address {address!r}: expected HOST:PORT (a head node's GCS address, e.g. "
                           "10.0.0.5:6379), ray://HOST:PORT (Ray Client) or auto")
    return host.strip("[]"), int(port)


def check_address(address: str | None) -> None:
    """Ray importable and ``address`` (when given) reachable, or one ClusterError line."""
    import_ray(address)
    if address is None:
        return
    target = _host_port(address)
    if target is None:
        return
    try:
        with socket.create_connection(target, timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        reason = "timed out" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise ClusterError(f"--address {address}: cannot connect to {target[0]}:{target[1]} ({reason}); is a Ray "
                           "head running there (ray start --head) and reachable from this machine?") from None


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


@contextlib.contextmanager
def session(address: str | None = None, num_cpus: int | None = None):
    """Yield the ``ray`` module connected to ``address`` or to a new local Ray of ``num_cpus`` CPUs
    (loopback only); the session is shut down on exit unless it was open before.

    Args:
        address: A cluster's ``HOST:PORT`` to join; None starts a new local Ray of this process's own.
        num_cpus: The CPUs of a new local Ray (all of this machine's when None).
    """
    ray = import_ray(address)
    if ray.is_initialized():
        yield ray
        return
    check_address(address)
    local = address is None
    try:
        # "local": always a new Ray of its own; with None, Ray would join a cluster it finds on this machine
        # (RAY_ADDRESS, or the one a `ray start` or a test's ray.cluster_utils.Cluster last recorded in /tmp/ray)
        ray.init(address="local" if local else address, num_cpus=num_cpus if local else None,
                 include_dashboard=False if local else None,
                 log_to_driver=False, logging_level=logging.WARNING, configure_logging=True)
    except ConnectionError as exc:
        raise ClusterError(f"--address {address}: {exc}") from None
    try:
        if local:
            node = ray.util.get_node_ip_address()
            if not _is_loopback(node):
                raise ClusterError(f"the local Ray listens on {node}, not on the loopback interface only (Ray was "
                                   f"imported before {LOCAL_ONLY}=0 was set); start it from a fresh process")
        yield ray
    finally:
        ray.shutdown()


def describe(ray) -> str:
    """One line: the cluster's nodes, CPUs and GPUs."""
    resources = ray.cluster_resources()
    nodes = sum(1 for n in ray.nodes() if n.get("Alive"))
    gpus = resources.get("GPU", 0)
    return f"Ray: {nodes} node(s), {resources.get('CPU', 0):g} CPU(s)" + (f", {gpus:g} GPU(s)" if gpus else "")
