"""The Dask cluster of `avops batch` is private: TLS with a per-batch certificate; a remote scheduler is reached with its Dask security configuration."""

from __future__ import annotations

import datetime
import json
import os
import socket
import ssl
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mission.batch import BatchInputError, open_client

ROOT = Path(__file__).resolve().parents[1]


def _square(x: int) -> int:
    return x * x


def _tls_without_certificate(address: str) -> bytes:
    """What a TLS client with no certificate gets from the scheduler: b"" or an SSL error (the server wants one)."""
    host, port = address.removeprefix("tls://").rsplit(":", 1)
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.check_hostname = False
    ctx.verify_mode = ssl.CERT_NONE
    with socket.create_connection((host, int(port)), timeout=5) as raw, ctx.wrap_socket(raw) as s:
        s.sendall(b"\x00" * 64)
        return s.recv(64)


def test_an_anonymous_client_is_refused_by_the_batch_cluster() -> None:
    """The LocalCluster listens on tls://127.0.0.1; a client without its certificate (plain TCP, TLS with no client
    certificate, or another Dask certificate) is refused, while the batch's own client runs tasks on it."""
    from distributed import Client
    from distributed.security import Security

    with open_client(workers=1) as client:
        address = client.scheduler.address
        assert client.submit(_square, 7).result(timeout=60) == 49
        for attempt in ({"address": "tcp://" + address.split("://", 1)[1]}, {"address": address, "security": Security.temporary()}):
            with pytest.raises((OSError, TimeoutError)):
                intruder = Client(**attempt, timeout="3s")
                intruder.close()  # reached only if the scheduler let it in: the test then fails above
        assert address.startswith("tls://127.0.0.1:")
        try:
            answer = _tls_without_certificate(address)
        except (ssl.SSLError, ConnectionError):
            answer = b""
        assert answer == b""
        assert client.submit(_square, 8).result(timeout=60) == 64  # still serving the batch


def _certificate(folder: Path) -> tuple[Path, Path]:
    """A self-signed certificate and its key (the cluster's CA and every role's certificate, as Security.temporary makes)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "avops-test-cluster")])
    now = datetime.datetime.now(datetime.timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=1))
            .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
            .add_extension(x509.SubjectAlternativeName([x509.DNSName("localhost"), x509.DNSName("avops-test-cluster")]), critical=False)
            .sign(key, hashes.SHA256()))
    cert_path, key_path = folder / "cluster.pem", folder / "cluster.key"
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))
    return cert_path, key_path


def _config(folder: Path, cert: Path, key: Path) -> Path:
    """The Dask configuration file shared by the scheduler, the worker and `avops batch --security`."""
    roles = "\n".join(f"      {role}:\n        cert: {cert}\n        key: {key}" for role in ("scheduler", "worker", "client"))
    path = folder / "dask" / "cluster.yaml"
    path.parent.mkdir()
    path.write_text(f"distributed:\n  comm:\n    require-encryption: true\n    tls:\n      ca-file: {cert}\n{roles}\n")
    return path


def _cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    from mission.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(list(args))
    out = capsys.readouterr()
    return int(exit_info.value.code or 0), out.out, out.err


@pytest.mark.slow
def test_a_secured_remote_scheduler_runs_the_batch(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`dask scheduler` and `dask worker` in their own processes with one TLS configuration (DASK_CONFIG): the batch's
    client (`--scheduler tls://... --security FILE`) runs a task on that worker; `avops batch` without the file, or
    over plain TCP, is refused before any run."""
    cert, key = _certificate(tmp_path)
    config = _config(tmp_path, cert, key)
    env = {**os.environ, "DASK_CONFIG": str(config.parent), "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    scheduler_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--protocol", "tls", "--host", "127.0.0.1",
                                       "--port", "0", "--no-dashboard", "--scheduler-file", str(scheduler_file)],
                                      env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tls://127.0.0.1:")
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "1", "--nthreads", "1",
                                       "--host", "127.0.0.1", "--no-dashboard", "--no-nanny"],
                                      env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with open_client(scheduler=address, security=config) as client:
            assert client.submit(pow, 7, 2).result(timeout=60) == 49  # a builtin: the worker imports nothing of the tests

        scenario = str(ROOT / "examples" / "paper.toml")
        code, _, err = _cli(capsys, "batch", scenario, "--runs", "1", "--scheduler", address, "--out", str(tmp_path / "no"))
        assert code == 2 and f"--scheduler {address}: a TLS scheduler needs --security FILE" in err
        code, _, err = _cli(capsys, "batch", scenario, "--runs", "1", "--scheduler", "tcp://" + address.removeprefix("tls://"),
                            "--out", str(tmp_path / "plain"))
        assert code == 1 and "no Dask scheduler answered within 15 s, or it refused our credentials" in err
        assert not (tmp_path / "no").exists() or not any((tmp_path / "no").iterdir())
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_a_security_file_without_tls_settings_is_refused(tmp_path: Path) -> None:
    """--security names the file and the missing field (exit 2), before any connection."""
    bad = tmp_path / "plain.yaml"
    bad.write_text("distributed:\n  comm:\n    timeouts:\n      connect: 5s\n")
    with pytest.raises(BatchInputError, match=r"--security .*plain\.yaml: distributed\.comm\.tls: expected the TLS settings"):
        with open_client(scheduler="tls://127.0.0.1:1", security=bad):
            pass
    missing = tmp_path / "missing.yaml"
    missing.write_text(f"distributed:\n  comm:\n    tls:\n      ca-file: {tmp_path / 'nope.pem'}\n      client:\n        cert: {tmp_path / 'nope.pem'}\n")
    with pytest.raises(BatchInputError, match=r"missing\.yaml: distributed\.comm\.tls: cannot load the certificates"):
        with open_client(scheduler="tls://127.0.0.1:1", security=missing):
            pass
