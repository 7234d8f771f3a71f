"""A certificate authority and one node certificate it signs, made with openssl as
docs/security.md shows, for tests of Zenoh's mutual TLS."""
from __future__ import annotations

import subprocess
from pathlib import Path


def _openssl(*args, cwd) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=30)


def make_ca_and_node(d: Path, prefix: str = "", ips: tuple[str, ...] = ("127.0.0.1",)) -> None:
    """``{prefix}ca.pem`` and ``{prefix}node_cert.pem`` / ``node_key.pem`` in ``d``; the
    node's subjectAltName names ``ips`` (the addresses peers connect to) and localhost."""
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    _openssl("req", "-x509", *ec, "-keyout", f"{prefix}ca_key.pem", "-out", f"{prefix}ca.pem",
             "-days", "1", "-subj", "/CN=swarm-ca", cwd=d)
    _openssl("req", *ec, "-keyout", f"{prefix}node_key.pem", "-out", f"{prefix}node.csr",
             "-subj", "/CN=swarm-node", cwd=d)
    names = ",".join([f"IP:{ip}" for ip in ips] + ["DNS:localhost"])
    (d / "ext.cnf").write_text(f"subjectAltName={names}\n"
                               "basicConstraints=CA:FALSE\n"
                               "extendedKeyUsage=serverAuth,clientAuth\n")
    _openssl("x509", "-req", "-in", f"{prefix}node.csr", "-CA", f"{prefix}ca.pem", "-CAkey",
             f"{prefix}ca_key.pem", "-CAcreateserial", "-out", f"{prefix}node_cert.pem",
             "-days", "1", "-extfile", "ext.cnf", cwd=d)


def deployed(src: Path, d: Path, endpoint: str | None = None) -> Path:
    """A copy of a configs/zenoh deployment example with its /etc/formation/ files in
    ``d`` (one node certificate serves the router and the aircraft) and, for an
    aircraft, the router's endpoint instead of the example's."""
    text = (src.read_text().replace("/etc/formation/router_", "/etc/formation/node_")
            .replace("/etc/formation/", f"{d}/"))
    if endpoint is not None:
        text = text.replace("tls/192.168.10.1:7447", endpoint)
    out = d / src.name
    out.write_text(text)
    return out
