"""A bus only the operator's side can command: TLS links with client certificates (both ends
show a certificate signed by the project's own CA), and zenoh's access control, which lets
only the certificates named in `bus.commanders` publish `cmd/*` to this machine.

`make_certificates` writes the CA and one certificate per machine (`modpack bus certs`);
`tls_settings` and `access_control` are the zenoh config blocks the bus session uses."""

from __future__ import annotations

import datetime
import ipaddress
import os
from pathlib import Path
from typing import Iterable

CA_NAME = "modpack bus CA"
CA_DAYS = 3650
CERT_DAYS = 825


class CertificateError(ValueError):
    """A certificate that cannot be read or made (str: one line)."""


def _san(hosts: Iterable[str]):
    from cryptography import x509

    names, seen = [], set()
    for host in ["localhost", "127.0.0.1", *hosts]:
        if host in seen:
            continue
        seen.add(host)
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return x509.SubjectAlternativeName(names)


def _write_key(path: Path, key) -> None:
    from cryptography.hazmat.primitives import serialization

    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)  # a private key: its owner only
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _write_cert(path: Path, cert) -> None:
    from cryptography.hazmat.primitives import serialization

    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def make_certificates(out: Path, machines: dict[str, list[str]]) -> list[Path]:
    """Write ca.pem/ca.key and, per machine name, <name>.pem/<name>.key into `out` (created).
    A machine's certificate has its name as common name (what `bus.commanders` lists) and
    its hosts (addresses or DNS names the others connect to), localhost and 127.0.0.1 as
    subject alternative names. Refuses to overwrite an existing CA."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    out.mkdir(parents=True, exist_ok=True)
    if (out / "ca.pem").exists() or (out / "ca.key").exists():
        raise CertificateError(f"{out} already holds a CA (ca.pem): pick another folder, or remove it to start over")
    now = datetime.datetime.now(datetime.timezone.utc)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, CA_NAME)])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
          .serial_number(x509.random_serial_number()).not_valid_before(now)
          .not_valid_after(now + datetime.timedelta(days=CA_DAYS))
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False, data_encipherment=False,
                                       key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    written = [out / "ca.pem", out / "ca.key"]
    _write_cert(written[0], ca)
    _write_key(written[1], ca_key)
    for name, hosts in machines.items():
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder()
                .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])).issuer_name(ca_name)
                .public_key(key.public_key()).serial_number(x509.random_serial_number()).not_valid_before(now)
                .not_valid_after(now + datetime.timedelta(days=CERT_DAYS))
                .add_extension(_san(hosts), critical=False)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        _write_cert(out / f"{name}.pem", cert)
        _write_key(out / f"{name}.key", key)
        written += [out / f"{name}.pem", out / f"{name}.key"]
    return written


def common_name(cert_path: str) -> str:
    """The common name of a PEM certificate (a machine's name on the bus)."""
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    try:
        cert = x509.load_pem_x509_certificate(Path(cert_path).expanduser().read_bytes())
    except (OSError, ValueError) as err:
        raise CertificateError(f"cannot read the certificate {cert_path}: {err}") from None
    names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    if not names:
        raise CertificateError(f"{cert_path} has no common name")
    return str(names[0].value)


def tls_settings(ca: str, cert: str, key: str) -> dict:
    """zenoh's transport/link/tls block: mutual TLS, this machine's certificate on both the
    links it listens on and those it opens."""
    ca, cert, key = (str(Path(p).expanduser()) for p in (ca, cert, key))
    return {"root_ca_certificate": ca, "enable_mtls": True,
            "listen_certificate": cert, "listen_private_key": key,
            "connect_certificate": cert, "connect_private_key": key}


def access_control(namespace: str, robot: str, commanders: Iterable[str]) -> dict:
    """zenoh's access_control block: only the certificates named may put on
    <namespace>/<robot>/cmd/** into this session; everything else is allowed as before."""
    commands = [f"{namespace}/{robot}/cmd/**"]
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": [
            {"id": "commands", "permission": "allow", "flows": ["ingress"], "messages": ["put"], "key_exprs": commands},
            {"id": "no-commands", "permission": "deny", "flows": ["ingress"], "messages": ["put", "delete"],
             "key_exprs": commands},
        ],
        "subjects": [{"id": "commanders", "cert_common_names": sorted(set(commanders))}, {"id": "anyone"}],
        "policies": [{"rules": ["commands"], "subjects": ["commanders"]},
                     {"rules": ["no-commands"], "subjects": ["anyone"]}],
    }
