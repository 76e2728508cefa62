"""Dask worker plugins of the private local cluster (:func:`lossympc.sim.campaign.local_cluster`).

Kept apart so that importing :mod:`lossympc.sim.campaign` does not import ``distributed``
(about 0.7 s): in-process campaigns never need it.
"""

from __future__ import annotations

import signal
import threading
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

__all__ = ["IgnoreSigint", "NoHttp"]


class IgnoreSigint(WorkerPlugin):
    """Worker plugin: the worker processes ignore SIGINT, so that Ctrl-C (sent to the whole
    process group by a terminal) reaches only the client, which closes the cluster."""

    name = "lossympc-ignore-sigint"

    def setup(self, worker: Any) -> None:
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)


class NoHttp(WorkerPlugin):
    """Worker plugin: close the worker's HTTP server (distributed always starts one; its
    routes are emptied by ``campaign._PRIVATE_CONFIG`` so it serves nothing meanwhile)."""

    name = "lossympc-no-http"

    def setup(self, worker: Any) -> None:
        server = getattr(worker, "http_server", None)
        if server is not None:
            server.stop()
