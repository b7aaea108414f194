"""Throw-away certificates for TLS / mTLS tests and examples (``cryptography`` package).

    python -m server.certs DIR [NAME ...]

writes ``DIR/ca.pem`` (a self-signed CA), ``DIR/service.{pem,key}`` (the service's server
certificate, valid for ``localhost`` and ``127.0.0.1``) and, for every NAME (default
``robot intruder``), ``DIR/NAME.{pem,key}``: a client certificate whose common name is NAME,
which the access-control rules of ``server/configs/tls_acl_service.json5`` match. With
``--rogue``, ``DIR/rogue/`` gets a second CA and a ``robot`` certificate signed by it (a
client the service must refuse at the handshake). Keys are EC P-256, PKCS#8, unencrypted:
for tests and demos only.
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
from pathlib import Path


def _name(common_name: str):
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "occtrack test"),
            x509.NameAttribute(NameOID.COMMON_NAME, common_name),
        ]
    )


def _write_key(key, path: Path) -> None:
    from cryptography.hazmat.primitives import serialization

    path.write_bytes(
        key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    )
    path.chmod(0o600)


def _certificate(subject: str, issuer_name, issuer_key, public_key, *, ca: bool, server: bool = False):
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID

    now = datetime.datetime.now(datetime.UTC)
    builder = (
        x509.CertificateBuilder()
        .subject_name(_name(subject))
        .issuer_name(issuer_name or _name(subject))
        .public_key(public_key)
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=2))
        .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
    )
    if ca:
        builder = builder.add_extension(
            x509.KeyUsage(True, False, False, False, False, True, True, False, False), critical=True
        )
    else:
        builder = builder.add_extension(
            x509.KeyUsage(True, False, False, False, False, False, False, False, False), critical=True
        )
        usage = (
            [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
            if server
            else [ExtendedKeyUsageOID.CLIENT_AUTH]
        )
        builder = builder.add_extension(x509.ExtendedKeyUsage(usage), critical=False)
        names = (
            [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
            if server
            else [x509.DNSName(subject)]
        )
        builder = builder.add_extension(x509.SubjectAlternativeName(names), critical=False)
    return builder.sign(issuer_key, hashes.SHA256())


def _pem(cert) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return cert.public_bytes(serialization.Encoding.PEM)


def make_pki(folder: str | Path, clients: tuple[str, ...] = ("robot", "intruder"), rogue: bool = False) -> Path:
    """Write the CA, the service certificate and one client certificate per name; returns ``folder``."""
    from cryptography.hazmat.primitives.asymmetric import ec

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = _certificate("occtrack test CA", None, ca_key, ca_key.public_key(), ca=True)
    (folder / "ca.pem").write_bytes(_pem(ca))
    for name, server in (("service", True), *((c, False) for c in clients)):
        key = ec.generate_private_key(ec.SECP256R1())
        cert = _certificate(
            "occtrack-service" if server else name, ca.subject, ca_key, key.public_key(), ca=False, server=server
        )
        (folder / f"{name}.pem").write_bytes(_pem(cert))
        _write_key(key, folder / f"{name}.key")
    if rogue:
        make_pki(folder / "rogue", ("robot",), rogue=False)
    return folder


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m server.certs", description="Write throw-away test certificates for the TLS/mTLS configs."
    )
    parser.add_argument("folder", type=Path)
    parser.add_argument(
        "names", nargs="*", default=["robot", "intruder"], help="client common names (default robot intruder)"
    )
    parser.add_argument(
        "--rogue",
        action="store_true",
        help="also a CA and a robot certificate the service does not trust, in FOLDER/rogue",
    )
    args = parser.parse_args(argv)
    make_pki(args.folder, tuple(args.names), args.rogue)
    print(f"wrote {args.folder}/ca.pem, service.pem/.key, " + ", ".join(f"{n}.pem/.key" for n in args.names))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
