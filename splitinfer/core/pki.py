"""The swarm's certificate authority for mutual TLS (``--tls``), made with ``cryptography``.

The CA's key is an EC P-256 key derived from the master secret (HKDF-SHA256 to a scalar), so
the coordinator and ``splitinfer credential`` agree on it with no CA file to keep: whoever holds
the master secret can issue certificates, and nobody else can. Each member gets a leaf
certificate of its own (EC P-256, signed by the CA) whose common name is its identity
(:func:`member_name`: ``uav-<i>``, ``coordinator``), which Zenoh's access control names as the
subject of its rules. Links verify the chain to the CA on both ends (mutual TLS), not host
names: members are named by certificate, and a UAV's address is whatever its radio gives it.
"""
from __future__ import annotations

import datetime
from dataclasses import dataclass

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.hazmat.primitives.kdf.hkdf import HKDF
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

COORDINATOR_NAME = "coordinator"
CA_NAME = "splitinfer swarm CA"
#: how long an issued member certificate is valid
LEAF_DAYS = 365
_P256_ORDER = 0xFFFFFFFF00000000FFFFFFFFFFFFFFFFBCE6FAADA7179E84F3B9CAC2FC632551


def member_name(uav: int | None) -> str:
    """The certificate common name (and access-control subject) of UAV ``uav``; None: the coordinator's."""
    return COORDINATOR_NAME if uav is None else f"uav-{int(uav)}"


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _pem_key(key) -> str:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption()).decode()


def _pem_cert(cert: x509.Certificate) -> str:
    return cert.public_bytes(serialization.Encoding.PEM).decode()


@dataclass(frozen=True)
class TlsIdentity:
    """What one member presents on its links: its certificate and key, and the CA it trusts."""
    name: str
    cert_pem: str
    key_pem: str
    ca_pem: str

    def to_json(self) -> dict:
        return {"name": self.name, "cert": self.cert_pem, "key": self.key_pem, "ca": self.ca_pem}

    @classmethod
    def from_json(cls, d: dict) -> "TlsIdentity":
        return cls(str(d["name"]), str(d["cert"]), str(d["key"]), str(d["ca"]))

    def common_name(self) -> str:
        """The common name its certificate really carries."""
        cert = x509.load_pem_x509_certificate(self.cert_pem.encode())
        return cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value


class Authority:
    """The swarm's CA: its key from the master secret, its certificate made here."""

    def __init__(self, master: bytes) -> None:
        seed = HKDF(hashes.SHA256(), 48, b"splitinfer/ca/v1", b"splitinfer/ca-key/v1").derive(bytes(master))
        self._key = ec.derive_private_key(int.from_bytes(seed, "big") % (_P256_ORDER - 1) + 1, ec.SECP256R1())
        now = datetime.datetime.now(datetime.timezone.utc)
        self.cert = (x509.CertificateBuilder().subject_name(_name(CA_NAME)).issuer_name(_name(CA_NAME))
                     .public_key(self._key.public_key()).serial_number(x509.random_serial_number())
                     .not_valid_before(now - datetime.timedelta(hours=1))
                     .not_valid_after(now + datetime.timedelta(days=10 * 365))
                     .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                     .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                                  content_commitment=False, key_encipherment=False,
                                                  data_encipherment=False, key_agreement=False,
                                                  encipher_only=False, decipher_only=False), critical=True)
                     .sign(self._key, hashes.SHA256()))
        self.ca_pem = _pem_cert(self.cert)

    def issue(self, name: str, days: int = LEAF_DAYS) -> TlsIdentity:
        """A fresh key and a certificate for common name ``name``, for both ends of a link."""
        key = ec.generate_private_key(ec.SECP256R1())
        now = datetime.datetime.now(datetime.timezone.utc)
        cert = (x509.CertificateBuilder().subject_name(_name(name)).issuer_name(self.cert.subject)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - datetime.timedelta(hours=1))
                .not_valid_after(now + datetime.timedelta(days=days))
                .add_extension(x509.SubjectAlternativeName([x509.DNSName(name)]), critical=False)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
                .sign(self._key, hashes.SHA256()))
        return TlsIdentity(name, _pem_cert(cert), _pem_key(key), self.ca_pem)
