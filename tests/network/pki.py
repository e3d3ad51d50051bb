"""A local certificate authority made with the ``openssl`` command line (the same commands as
docs/security.md), for TLS with mutual authentication between the machines of a graph.

Certificates are ECDSA P-256; each machine's certificate serves both as its server
certificate (zenoh verifies the name against the address it connects to, so the machine's IP
addresses go in subjectAltName) and as its client certificate (mTLS). The common name (CN) is
what zenoh's access control matches (``cert_common_names``).
"""
from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass


def skip_reason() -> str | None:
    return None if shutil.which("openssl") else "the 'openssl' command is missing (apt-get install openssl)"


def _openssl(*args: str, cwd: str) -> None:
    r = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"openssl {' '.join(args)} failed: {r.stderr.strip()}")


@dataclass
class Cert:
    cert: str
    key: str


def make_ca(d: str, name: str = "ca", cn: str = "atlas-flow local CA", days: int = 3650) -> Cert:
    os.makedirs(d, exist_ok=True)
    _openssl("req", "-x509", "-new", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", f"{name}.key", "-out", f"{name}.pem", "-days", str(days), "-subj", f"/CN={cn}",
             "-addext", "basicConstraints=critical,CA:TRUE",
             "-addext", "keyUsage=critical,keyCertSign,cRLSign", cwd=d)
    return Cert(os.path.join(d, f"{name}.pem"), os.path.join(d, f"{name}.key"))


def make_cert(d: str, ca: Cert, cn: str, ips: list[str] = (), dns: list[str] = (), days: int = 825) -> Cert:
    """A certificate for ``cn`` signed by ``ca``, valid as TLS server and client."""
    san = ",".join([f"IP:{ip}" for ip in ips] + [f"DNS:{n}" for n in (list(dns) or [cn])])
    ext = os.path.join(d, f"{cn}.ext")
    with open(ext, "w", encoding="ascii") as f:
        f.write(f"subjectAltName={san}\nbasicConstraints=critical,CA:FALSE\n"
                "keyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n")
    _openssl("req", "-new", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", f"{cn}.key", "-out", f"{cn}.csr", "-subj", f"/CN={cn}", cwd=d)
    _openssl("x509", "-req", "-in", f"{cn}.csr", "-CA", ca.cert, "-CAkey", ca.key, "-CAcreateserial",
             "-out", f"{cn}.pem", "-days", str(days), "-extfile", f"{cn}.ext", cwd=d)
    return Cert(os.path.join(d, f"{cn}.pem"), os.path.join(d, f"{cn}.key"))
