"""Scale-out on JAX's own machinery: a 1-D ``Mesh`` over devices, ``NamedSharding`` of batch axes.

Everything jaxgen batches is embarrassingly parallel along one leading axis (envs, GA
individuals, training seeds), so one mesh axis ``"batch"`` serves all of them: arrays are split
along their leading axis, parameters stay replicated, and either ``jit`` (GSPMD) partitions the
vmapped computation or, for programs with data-dependent loops, each device runs it on its own
slice (``per_device``, ``shard_map``); no code changes inside the jitted functions.

  * ``make_mesh(num_devices)``: the mesh (all devices by default).
  * ``shard_leading(tree, mesh)``: device_put every leaf split along axis 0 (size must divide).
  * ``replicate(tree, mesh)``: every leaf on every device.
  * ``per_device(fn, mesh, split)``: ``fn`` run by each device on its slice of the split arguments.
  * ``jaxgen.ga.sharded_fitness(fitness_fn, mesh)``: a GA fitness whose population is scored per device
    inside ``evolve``: the population is scored in parallel.
  * ``jaxgen.dqn.run_training(..., mesh=mesh)`` trains the seeds per device (S % devices == 0).
  * ``initialize()``: ``jax.distributed.initialize`` from environment variables, for several
    hosts (see the README, "Several devices and hosts"); ``to_host(tree)`` fetches results
    whose shards live on other hosts; ``is_main_process()`` says who writes files.

Env steps and GA scores are the same bits as on one device (tested with
``--xla_force_host_platform_device_count``). Trained parameters round differently in the
partitioned program and drift apart as training goes on (within 1e-5 after 100 updates; about 1%
relative after 18k env steps); on the same number of devices they are the same bits, whether the
devices are local or spread over hosts (tested with two local processes).
"""

from __future__ import annotations

import os
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "batch"
ENV_COORDINATOR = "JAXGEN_COORDINATOR"  # host:port of process 0
ENV_NUM_PROCESSES = "JAXGEN_NUM_PROCESSES"
ENV_PROCESS_ID = "JAXGEN_PROCESS_ID"
HOST_VARIABLES = (ENV_COORDINATOR, ENV_NUM_PROCESSES, ENV_PROCESS_ID)


def make_mesh(num_devices: int | None = None) -> Mesh:
    """A 1-D mesh with axis ``"batch"`` over the first ``num_devices`` devices (None: all).

    Raises:
      ValueError: ``num_devices`` is not in [1, jax.device_count()].
    """
    devices = jax.devices()
    if num_devices is None:
        num_devices = len(devices)
    if (
        isinstance(num_devices, bool)
        or not isinstance(num_devices, int)
        or not (1 <= num_devices <= len(devices))
    ):
        raise ValueError(
            f"num_devices must be an integer in [1, {len(devices)}] (the devices JAX sees), got"
            f" {num_devices!r}"
        )
    return Mesh(np.array(devices[:num_devices]), (AXIS,))


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Split along the leading axis."""
    return NamedSharding(mesh, PartitionSpec(AXIS))


def replicated(mesh: Mesh) -> NamedSharding:
    """The sharding that keeps a full copy on every device of ``mesh`` (parameters)."""
    return NamedSharding(mesh, PartitionSpec())


def check_divisible(size: int, mesh: Mesh, what: str) -> None:
    """Raises ValueError naming ``what`` unless ``size`` is a multiple of the mesh's device count."""
    devices = mesh.devices.size
    if size % devices:
        raise ValueError(f"{what} = {size} must be a multiple of the {devices} devices of the mesh")


def shard_leading(tree: Any, mesh: Mesh) -> Any:
    """``device_put`` of every leaf split along its leading axis (which the device count divides).

    Raises:
      ValueError: a leaf is a scalar or its leading axis is not a multiple of the devices.
    """
    for leaf in jax.tree.leaves(tree):
        if np.ndim(leaf) == 0:
            raise ValueError("shard_leading needs arrays with a leading batch axis, got a scalar")
        check_divisible(np.shape(leaf)[0], mesh, "the leading axis")
    split, whole = batch_sharding(mesh), replicated(mesh)
    # Zero-size leaves (e.g. no waypoints: int32[B, 0, 2]) are replicated: XLA gives them that
    # sharding on output, so a loop fed its own output would otherwise see a new input sharding
    # (a recompile under jit, an error for an AOT-compiled function).
    return jax.tree.map(lambda x: jax.device_put(x, split if np.size(x) else whole), tree)


def per_device(fn: Any, mesh: Mesh, split: tuple[bool, ...] = (True,)) -> Any:
    """``fn`` run by each device on its own slice (``jax.shard_map``; no collectives).

    ``split[i]`` says whether argument i is split along its leading axis (else every device gets
    all of it, e.g. a key); every output is batched along its leading axis and comes back split.
    For programs with data-dependent loops (BFS, episodes): partitioned by GSPMD instead, every
    iteration of such a loop would agree on its condition across devices.
    """
    batched, whole = PartitionSpec(AXIS), PartitionSpec()
    return jax.shard_map(
        fn,
        mesh=mesh,
        in_specs=tuple(batched if s else whole for s in split),
        out_specs=batched,
        check_vma=False,  # no collectives inside; the loops' carries need no vma typing
    )


def to_host(tree: Any) -> Any:
    """``jax.device_get`` that also works on several hosts.

    An array spread over other processes' devices (a mesh spanning hosts) cannot be fetched
    directly; it is gathered first (``multihost_utils.process_allgather``, a collective: every
    process must make the same call). On one host this is exactly ``jax.device_get``.
    """

    def one(x: Any) -> Any:
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            from jax.experimental import multihost_utils

            return np.asarray(multihost_utils.process_allgather(x, tiled=True))
        return jax.device_get(x)

    return jax.tree.map(one, tree)


def is_main_process() -> bool:
    """True on process 0 (the one that writes result files in a multi-host run)."""
    return jax.process_index() == 0


def replicate(tree: Any, mesh: Mesh) -> Any:
    """``device_put`` of every leaf to every device of the mesh."""
    return jax.device_put(tree, replicated(mesh))


def initialize(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
) -> bool:
    """``jax.distributed.initialize`` from arguments or the environment; True if it ran.

    Reads ``JAXGEN_COORDINATOR`` (``host:port`` of process 0), ``JAXGEN_NUM_PROCESSES`` and
    ``JAXGEN_PROCESS_ID`` when the arguments are None. With none of them set it does nothing and
    returns False (one host). Call it before any other JAX call.

    Raises:
      ValueError: only some of the three are set, or the numbers are not valid.
    """
    coordinator = coordinator or os.environ.get(ENV_COORDINATOR)
    num = num_processes if num_processes is not None else os.environ.get(ENV_NUM_PROCESSES)
    pid = process_id if process_id is not None else os.environ.get(ENV_PROCESS_ID)
    given = [v is not None and v != "" for v in (coordinator, num, pid)]
    if not any(given):
        return False
    if not all(given):
        raise ValueError(
            f"multi-host needs all of {ENV_COORDINATOR}, {ENV_NUM_PROCESSES} and {ENV_PROCESS_ID}"
            f" (got coordinator={coordinator!r}, num_processes={num!r}, process_id={pid!r})"
        )
    try:
        num, pid = int(num), int(pid)
    except (TypeError, ValueError):
        raise ValueError(
            f"{ENV_NUM_PROCESSES} and {ENV_PROCESS_ID} must be integers, got {num!r}, {pid!r}"
        ) from None
    if num < 1 or not 0 <= pid < num:
        raise ValueError(
            f"need num_processes >= 1 and 0 <= process_id < num_processes, got {num}, {pid}"
        )
    if ":" not in str(coordinator):
        raise ValueError(f"{ENV_COORDINATOR} must be host:port, got {coordinator!r}")
    # CPU processes need a collectives backend for cross-process sums (no effect on GPU/TPU).
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num, process_id=pid)
    return True
