"""A campaign's rows flown on a Dask distributed scheduler (``campaign --cluster ADDRESS``).

Dask rather than Ray: a campaign is a map of one pure function over independent rows,
which Dask's ``Client.map`` and ``as_completed`` are; distributed is pip-only, pure
Python, starts a scheduler and workers as plain processes (``dask scheduler``,
``dask worker ADDRESS``) and runs a LocalCluster in a test; Ray brings its own
object store, dashboard and native wheels for the same map. Every worker needs this
package installed and the scenario at the same path (a bundled scenario's name, or a
file on a shared disk): a task carries the plan, not the files.
"""
from __future__ import annotations

from typing import Callable

from swarm.campaign.rows import fly

CONNECT_TIMEOUT_S = 30.0


def fly_on_cluster(address: str, tasks: list[dict], on_row: Callable[[dict], None]) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        from messages.config import ConfigError
        raise ConfigError(f"--cluster {address}: needs Dask's distributed (pip install "
                          "'formation-flight[cluster]')") from None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S)
    except OSError as e:
        raise RuntimeError(f"--cluster {address}: no scheduler answered: {e}") from None
    try:
        futures = client.map(fly, tasks, pure=False)
        try:
            for fut in as_completed(futures):
                on_row(fut.result())
        except BaseException:
            client.cancel(futures)
            raise
    finally:
        client.close()
