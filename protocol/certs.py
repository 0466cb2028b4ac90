"""The certificates of a secure session: one certificate authority, and a key and certificate per process,
made with PyCA ``cryptography`` (no shell calls to openssl).

Keys are ECDSA P-256 (what rustls, Zenoh's TLS, accepts everywhere). A process's identity is its
certificate's common name: ``router``, ``scene-server``, ``launcher`` or a camera id; the router's
access-control list (protocol/access.py) grants rights by that name.
"""
from __future__ import annotations

import datetime
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

VALID_DAYS = 365
CA_NAME = "Vantage session CA"


@dataclass(frozen=True)
class Authority:
    """A CA's key and certificate, able to issue more."""

    key: ec.EllipticCurvePrivateKey
    certificate: x509.Certificate


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "Vantage"),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _builder(subject: x509.Name, issuer: x509.Name, public_key, not_before: datetime.datetime,
             valid_days: float) -> x509.CertificateBuilder:
    return (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer).public_key(public_key)
            .serial_number(x509.random_serial_number()).not_valid_before(not_before)
            .not_valid_after(not_before + datetime.timedelta(days=valid_days)))


def _now() -> datetime.datetime:
    # an hour back: a machine whose clock is a little behind the CA's still accepts a fresh certificate
    return datetime.datetime.now(datetime.timezone.utc) - datetime.timedelta(hours=1)


def new_authority(valid_days: float = 10 * VALID_DAYS) -> Authority:
    key = ec.generate_private_key(ec.SECP256R1())
    certificate = (_builder(_name(CA_NAME), _name(CA_NAME), key.public_key(), _now(), valid_days)
                   .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                   .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                                content_commitment=False, key_encipherment=False,
                                                data_encipherment=False, key_agreement=False,
                                                encipher_only=False, decipher_only=False), critical=True)
                   .sign(key, hashes.SHA256()))
    return Authority(key, certificate)


def _alt_names(hosts: list[str]) -> list[x509.GeneralName]:
    names: list[x509.GeneralName] = []
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return names


def issue(authority: Authority, common_name: str, hosts: list[str] = (), *, not_before: datetime.datetime | None = None,
          valid_days: float = VALID_DAYS) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A key and a certificate for ``common_name``, signed by ``authority``, valid for TLS clients and
    servers; ``hosts`` (IP addresses or DNS names) go in the subjectAltName, which a server's
    certificate needs (rustls checks the name a client connects to there, never the common name)."""
    key = ec.generate_private_key(ec.SECP256R1())
    builder = (_builder(_name(common_name), authority.certificate.subject, key.public_key(),
                        not_before or _now(), valid_days)
               .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
               .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                     ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False))
    # rustls wants a subjectAltName on every end-entity certificate; a client's holds its own name
    alt_names = _alt_names(list(hosts)) or [x509.DNSName(common_name)]
    builder = builder.add_extension(x509.SubjectAlternativeName(alt_names), critical=False)
    return key, builder.sign(authority.key, hashes.SHA256())


def write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    """A PEM private key, readable by its owner only (created so, never widened for a moment)."""
    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    path.unlink(missing_ok=True)
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(descriptor, "wb") as handle:
        handle.write(data)


def write_certificate(path: Path, certificate: x509.Certificate) -> None:
    path.write_bytes(certificate.public_bytes(serialization.Encoding.PEM))


def load_authority(key_path: Path, certificate_path: Path) -> Authority:
    key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
    return Authority(key, x509.load_pem_x509_certificate(certificate_path.read_bytes()))


def common_name(certificate_path: Path) -> str:
    certificate = x509.load_pem_x509_certificate(Path(certificate_path).read_bytes())
    return certificate.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value


def expiry(certificate_path: Path) -> datetime.datetime:
    return x509.load_pem_x509_certificate(Path(certificate_path).read_bytes()).not_valid_after_utc
