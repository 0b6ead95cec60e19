"""`placemate certs DIR`: a robot's private certificate authority and one TLS certificate
per process, for `deploy/secure.toml`.

Each certificate's common name is its process's name; the router's access control
(`bus.writers`) matches identities by that name. Files in DIR:

- `ca.pem` (the CA's certificate, every process trusts it) and `ca.key` (its key: only
  needed to issue more certificates, keep it off the robot once done);
- `<name>.pem` and `<name>.key` for every process, `supervisor` (it hosts the router, so its
  certificate names the router's addresses) and `operator` (tools and people: `placemate
  trial`, `status`, `echo`, `record`).

An existing CA in DIR is reused, so certificates added later join the same robot.
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import os
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from placemate.runtime.tls import NAME_RE, OPERATOR_IDENTITY, ROUTER_IDENTITY, ca_path, cert_path, key_path

if TYPE_CHECKING:
    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric import ec

PROCESS_NAMES = ("tracking", "speech", "planner", "arm", "face")
DEFAULT_HOSTS = ("localhost", "127.0.0.1")
CA_NAME = "placemate robot CA"


@dataclass(frozen=True)
class Issued:
    name: str
    cert: Path
    key: Path


def check_name(name: str) -> str:
    if not NAME_RE.match(name) or name == "ca":
        raise ValueError(f"certificate name {name!r}: use a process name (letters, digits, _ and -), not 'ca'")
    return name


def _new_key() -> ec.EllipticCurvePrivateKey:
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    from cryptography.hazmat.primitives import serialization

    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    # Created private (0600) from the start: the key is never readable by others, even briefly.
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, 0o600)


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    from cryptography.hazmat.primitives import serialization

    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _subject(common_name: str) -> x509.Name:
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "placemate"),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _load_or_make_ca(folder: Path, days: int) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey, bool]:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec

    cert_file, key_file = ca_path(folder), key_path(folder, "ca")
    if cert_file.exists() and key_file.exists():
        cert = x509.load_pem_x509_certificate(cert_file.read_bytes())
        key = serialization.load_pem_private_key(key_file.read_bytes(), password=None)
        if not isinstance(key, ec.EllipticCurvePrivateKey):
            raise ValueError(f"{key_file} is not an EC key written by `placemate certs`; move it away to start anew")
        return cert, key, False
    if cert_file.exists() or key_file.exists():
        raise ValueError(f"{folder} has only one of ca.pem and ca.key; restore the other or remove both to start anew")
    key = _new_key()
    now = datetime.datetime.now(datetime.UTC)
    name = _subject(CA_NAME)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False, key_encipherment=False,
                                     data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                     crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    _write_key(key_file, key)
    _write_cert(cert_file, cert)
    return cert, key, True


def _alt_name(host: str) -> x509.GeneralName:
    from cryptography import x509

    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def _issue(ca_cert: x509.Certificate, ca_key: ec.EllipticCurvePrivateKey, name: str,
           hosts: Sequence[str], days: int) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """A process's certificate. Only the router's may serve (serverAuth, with the
    router's addresses), so no other process's key can pose as the router."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID

    key = _new_key()
    now = datetime.datetime.now(datetime.UTC)
    serves = name == ROUTER_IDENTITY
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH] + ([ExtendedKeyUsageOID.SERVER_AUTH] if serves else [])
    builder = (
        x509.CertificateBuilder()
        .subject_name(_subject(name))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                     data_encipherment=False, key_agreement=False, key_cert_sign=False,
                                     crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
    )
    if serves:
        builder = builder.add_extension(x509.SubjectAlternativeName([_alt_name(h) for h in hosts]), critical=False)
    return builder.sign(ca_key, hashes.SHA256()), key


def generate(folder: Path, names: Iterable[str], hosts: Sequence[str] = DEFAULT_HOSTS,
             days: int = 825) -> list[Issued]:
    """Write (or reuse) the CA in `folder` and a fresh certificate and key for each name;
    `hosts` are the DNS names and IP addresses the router is reached at."""
    wanted = [check_name(n) for n in dict.fromkeys(names)]
    if not wanted:
        raise ValueError("no certificate names given")
    if days < 1:
        raise ValueError(f"days must be at least 1; got {days}")
    if ROUTER_IDENTITY in wanted and not hosts:
        raise ValueError("the supervisor's certificate needs at least one --host (the router's address)")
    folder.mkdir(parents=True, exist_ok=True)
    ca_cert, ca_key, _ = _load_or_make_ca(folder, days)
    out = []
    for name in wanted:
        cert, key = _issue(ca_cert, ca_key, name, hosts, days)
        _write_key(key_path(folder, name), key)
        _write_cert(cert_path(folder, name), cert)
        out.append(Issued(name, cert_path(folder, name), key_path(folder, name)))
    return out


def endpoint_host(endpoint: str) -> str | None:
    """The host of a `tls/HOST:PORT` endpoint (brackets of an IPv6 address removed)."""
    if not endpoint.startswith("tls/"):
        return None
    address = endpoint[len("tls/"):].split("#", 1)[0]
    host = (address.rsplit(":", 1)[0] if ":" in address else address).strip("[]")
    # A wildcard address is where the router listens, never what a client dials.
    return host if host and host not in ("0.0.0.0", "::") else None


def cli(argv: Sequence[str]) -> int:
    ap = argparse.ArgumentParser(prog="placemate certs", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dir", help="folder for the CA, certificates and keys (created if missing)")
    ap.add_argument("--deploy", default="",
                    help="issue for the processes of this deploy file, and add its router's tls addresses")
    ap.add_argument("--name", action="append", default=[], metavar="NAME",
                    help="issue for this process name too (repeatable)")
    ap.add_argument("--host", action="append", default=[], metavar="HOST",
                    help="a DNS name or IP address the router is reached at (repeatable; "
                         f"default {', '.join(DEFAULT_HOSTS)})")
    ap.add_argument("--days", type=int, default=825, help="validity in days (default 825)")
    a = ap.parse_args(list(argv))
    hosts = list(a.host) or list(DEFAULT_HOSTS)
    processes: list[str] = list(PROCESS_NAMES)
    if a.deploy:
        from placemate.runtime.config import ConfigError, load_deploy

        try:
            deploy = load_deploy(a.deploy)
        except ConfigError as e:
            print(f"{a.deploy}: {e}", file=sys.stderr)
            return 2
        processes = list(deploy.processes)
        hosts += [h for h in map(endpoint_host, deploy.bus.router_listen) if h and h not in hosts]
    names = [ROUTER_IDENTITY, OPERATOR_IDENTITY, *processes, *a.name]
    try:
        issued = generate(Path(a.dir), names, hosts, a.days)
    except ValueError as e:
        print(f"placemate certs: {e}", file=sys.stderr)
        return 2
    print(f"{ca_path(Path(a.dir))}: the robot's CA (keep {key_path(Path(a.dir), 'ca')} private)")
    for item in issued:
        print(f"{item.cert}: {item.name}")
    print(f"the router ({ROUTER_IDENTITY}) answers as: {', '.join(hosts)}")
    return 0
