"""Training across processes (several hosts, or several processes on one) with `jax.distributed`.

Every process runs the same `python -m mjx_quad.train` command with its own `--process-id`; after
`initialize`, `jax.devices()` lists the devices of all processes and the training program is sharded
over all of them (environments and minibatches split, gradients averaged), as over the local devices
of one process. The run directory must be one shared filesystem path: process 0 writes the config,
logs and summary, and every process writes its own shards of each orbax checkpoint.

    python -m mjx_quad.train --coordinator host0:1234 --num-processes 2 --process-id 0 ...  # on host0
    python -m mjx_quad.train --coordinator host0:1234 --num-processes 2 --process-id 1 ...  # on host1
    python -m mjx_quad.train --coordinator auto ...   # SLURM, Open MPI, ...: JAX reads the cluster
"""

from __future__ import annotations

import numpy as np

# jax is imported inside the functions, as in train.py: the CLI's argument errors then fail before
# jax and its backends load.


def _check_address(coordinator: str) -> None:
    """Raises ValueError (one line) unless `coordinator` is HOST:PORT with a port in 1..65535."""
    host, sep, port = coordinator.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--coordinator={coordinator!r} must be HOST:PORT (port 1-65535) or 'auto'")


def initialize(coordinator: str | None, num_processes: int | None, process_id: int | None) -> None:
    """Joins the process group before anything touches a device; does nothing when `coordinator`
    is None. Raises ValueError (one line, before connecting) on inconsistent arguments."""
    if coordinator is None:
        if num_processes is not None or process_id is not None:
            raise ValueError("--num-processes and --process-id need --coordinator HOST:PORT")
        return
    import jax

    if coordinator == "auto":
        if num_processes is not None or process_id is not None:
            raise ValueError("--coordinator=auto reads the process count and id from the cluster; drop "
                             "--num-processes and --process-id")  # fmt: skip
        jax.distributed.initialize()
        return
    _check_address(coordinator)
    if num_processes is None or process_id is None:
        raise ValueError(f"--coordinator={coordinator} needs --num-processes N and --process-id I")
    if num_processes < 1:
        raise ValueError(f"--num-processes={num_processes} must be >= 1")
    if not 0 <= process_id < num_processes:
        raise ValueError(f"--process-id={process_id} must be in 0..{num_processes - 1} (--num-processes={num_processes})")
    jax.distributed.initialize(coordinator, num_processes=num_processes, process_id=process_id)


def is_primary() -> bool:
    """True in the process that writes the run's files and prints (process 0; the only one alone)."""
    import jax

    return jax.process_index() == 0


def barrier(name: str) -> None:
    """Waits until every process gets here (no-op in a single process)."""
    import jax

    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def agree(flag: bool) -> bool:
    """Process 0's value of `flag` in every process: decisions taken on one host's clock (a time
    limit) must be the same everywhere, or the processes would run different programs and hang."""
    import jax

    if jax.process_count() == 1:
        return flag
    from jax.experimental import multihost_utils

    return bool(multihost_utils.broadcast_one_to_all(np.asarray(flag)))
