"""Make a private certificate authority and one certificate per Zenoh node, for mutual TLS.

    python deploy/make_certs.py deploy/certs router sim monitor record

writes ``ca.pem`` (the authority, its key ``ca.key`` alongside) and ``<name>.pem`` / ``<name>.key``
for each name. Every certificate's common name is the node name, so the router's access control can
name subjects by ``cert_common_names``; every certificate is valid for ``localhost``, ``127.0.0.1``
and the node name as a host name (the service name inside compose), so ``verify_name_on_connect``
can stay on. Keys are ECDSA P-256, certificates valid for ``--days`` days (default 365).

A node reached under other host names too (the central router behind a compose alias, a public
name) gets them with ``--also NODE=HOST[,HOST...]``, e.g. ``--also router=central``; without it a
client verifying the name it connects to (``verify_name_on_connect``) refuses the certificate.

An existing ``ca.pem`` in the output folder is reused, so a new node can be added to a running
deployment without reissuing everyone's certificate. Private keys are written mode 0600.

Needs the ``cryptography`` package (``pip install cryptography``; it is in gearmon's test extras).
"""

from __future__ import annotations

import argparse
import datetime as dt
import ipaddress
import os
import re
import sys
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

# Matched whole (fullmatch): re's "$" would let a name with a trailing newline through.
NODE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9.-]{0,62}")


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    pem = key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(pem)


def _load_or_make_ca(out: Path, days: int) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    cert_path, key_path = out / "ca.pem", out / "ca.key"
    if cert_path.exists() and key_path.exists():
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
        return cert, key
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "gearmon CA")])
    now = dt.datetime.now(dt.timezone.utc)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=False, content_commitment=False, key_encipherment=False,
                data_encipherment=False, key_agreement=False, key_cert_sign=True, crl_sign=True,
                encipher_only=False, decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    _write_key(key_path, key)
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return cert, key


def _alt_name(host: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def make_node_certificate(
    out: Path, name: str, ca_cert: x509.Certificate, ca_key: ec.EllipticCurvePrivateKey, days: int,
    also: tuple[str, ...] = (),
) -> None:
    """Write ``<name>.pem`` and ``<name>.key``: a certificate for both TLS server and client use,
    valid for localhost, 127.0.0.1, the node name and the host names in ``also``."""
    key = ec.generate_private_key(ec.SECP256R1())
    now = dt.datetime.now(dt.timezone.utc)
    alt_names = {_alt_name(host) for host in ("localhost", "127.0.0.1", name, *also)}
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.SubjectAlternativeName(sorted(alt_names, key=str)), critical=False)
        .add_extension(
            x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
            critical=False,
        )
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False
        )
        .sign(ca_key, hashes.SHA256())
    )
    _write_key(out / f"{name}.key", key)
    (out / f"{name}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="output folder (created if absent)")
    parser.add_argument("names", nargs="+", help="node names; each becomes a certificate's common name")
    parser.add_argument("--days", type=int, default=365, help="validity in days (default 365)")
    parser.add_argument("--also", action="append", default=[], metavar="NODE=HOST[,HOST...]",
                        help="more host names NODE's certificate is valid for (repeatable), e.g. router=central")
    args = parser.parse_args(argv)
    if args.days < 1:
        parser.error(f"--days must be at least 1, got {args.days}")
    for name in args.names:
        if not NODE_NAME.fullmatch(name) or name == "ca":
            parser.error(f"node name {name!r} must be letters, digits, '.' or '-' (and not 'ca')")
    also: dict[str, tuple[str, ...]] = {}
    for item in args.also:
        node, _, hosts = item.partition("=")
        names = tuple(h for h in hosts.split(",") if h)
        if node not in args.names or not names or not all(NODE_NAME.fullmatch(h) or ":" in h for h in names):
            parser.error(f"--also {item!r}: expected NODE=HOST[,HOST...] with NODE one of the names given")
        also[node] = also.get(node, ()) + names
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        ca_cert, ca_key = _load_or_make_ca(args.out, args.days)
        for name in args.names:
            make_node_certificate(args.out, name, ca_cert, ca_key, args.days, also.get(name, ()))
    except OSError as exc:
        sys.stderr.write(f"make_certs: error: cannot write to {args.out}: {exc.strerror}\n")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
