"""The Dask cluster a batch runs on: a private TLS LocalCluster on 127.0.0.1, or a remote scheduler reached with
its Dask security configuration (Dask is imported only when a batch opens one)."""

from __future__ import annotations

import contextlib
import logging
import os
import re
from collections.abc import Iterator
from typing import Any

from logs.files import require_regular
from mission.errors import BatchError, BatchInputError

log = logging.getLogger(__name__)


def load_security(path: str | os.PathLike[str]) -> Any:
    """The distributed.Security of a Dask configuration file (YAML with distributed.comm.tls.*: ca-file, client.cert,
    client.key, require-encryption; the file `dask scheduler` and `dask worker` read through DASK_CONFIG), its
    certificates loaded now (BatchInputError, exit 2, naming the file and the field when one is missing or bad)."""
    import dask.config  # noqa: PLC0415
    import yaml  # noqa: PLC0415 - dask's own YAML library
    from distributed.security import Security  # noqa: PLC0415

    where = f"--security {path}"
    try:
        data = yaml.safe_load(require_regular(path, "--security").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise BatchInputError(f"{where}: expected a Dask configuration file (YAML), found: {exc}") from None
    tls = data
    for key in ("distributed", "comm", "tls"):
        tls = tls.get(key) if isinstance(tls, dict) else None
    if not isinstance(tls, dict) or not tls:
        raise BatchInputError(f"{where}: distributed.comm.tls: expected the TLS settings (ca-file, client.cert, client.key), found none")
    flat: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            flat[prefix] = value

    walk("", data)  # dotted keys: setting the nested mapping would replace all of dask's `distributed` defaults
    for field_name in ("ca-file", "client.cert"):
        value = flat.get(f"distributed.comm.tls.{field_name}")
        if not value:
            raise BatchInputError(f"{where}: distributed.comm.tls.{field_name}: expected a PEM file, found none")
    with dask.config.set(flat):
        security = Security()
    try:
        security.get_connection_args("client")  # reads and checks the certificates now, not at the first connection
    except (OSError, ValueError) as exc:
        raise BatchInputError(f"{where}: distributed.comm.tls: cannot load the certificates: {exc}") from None
    return security


@contextlib.contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None, security: str | os.PathLike[str] | None = None) -> Iterator[Any]:
    """A Dask client: on `scheduler` (e.g. tls://host:8786) with the Dask configuration file `security` (load_security),
    else on a private LocalCluster of `workers` worker processes (one thread each) bound to 127.0.0.1 with its
    dashboard on a free port. The LocalCluster speaks TLS with a certificate made for it alone
    (Security.temporary()): a client without it is refused, so no other user of the machine can run code in the
    batch. Closed (and the cluster stopped) on exit."""
    from distributed import Client, LocalCluster  # noqa: PLC0415 - Dask is only imported by batches
    from distributed.security import Security  # noqa: PLC0415

    if scheduler is not None:
        if not re.match(r"^(tcp|tls|inproc|ucx|ws|wss)://[^\s/]+$", scheduler):
            raise BatchInputError(f"--scheduler: expected an address like tls://HOST:8786, found {scheduler!r}")
        sec = load_security(security) if security is not None else None
        if scheduler.startswith("tls://") and sec is None:
            raise BatchInputError(f"--scheduler {scheduler}: a TLS scheduler needs --security FILE (the cluster's Dask configuration)")
        if sec is None:
            log.warning("--scheduler %s: an unsecured Dask scheduler runs code for anyone who reaches it (README: a secured cluster)", scheduler)
        try:
            client = Client(scheduler, timeout="15s", security=sec)
        except (OSError, TimeoutError) as exc:
            raise BatchError(f"--scheduler {scheduler}: no Dask scheduler answered within 15 s, or it refused our credentials ({exc})") from exc
        try:
            yield client
        finally:
            client.close()
        return
    if security is not None:
        raise BatchInputError("--security: configures the connection to --scheduler; the LocalCluster makes its own certificate")
    n = workers or os.cpu_count() or 1
    if n < 1:
        raise BatchInputError(f"--workers: expected a number of worker processes >= 1, found {n}")
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", security=Security.temporary(),
                           dashboard_address="127.0.0.1:0", silence_logs=logging.CRITICAL)  # a failed run is reported by its record
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def dashboard_link(client: Any) -> str | None:
    """The dashboard's URL, or None when the cluster has none."""
    try:
        return client.dashboard_link
    except (AttributeError, KeyError):
        return None
