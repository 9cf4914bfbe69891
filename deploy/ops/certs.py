"""``dgmem certs``: a certificate authority and one certificate per identity, for Zenoh mTLS.

Every process of a secured stack presents its own certificate; its common name is the
identity the router's access control knows it by (``dgmem.common.security``): a role
(``router``, ``memory``, ``learner``, ``recorder``, ``supervisor``, ``graph``, ``viewer``)
or an actor id, so two actors on one host cannot speak for each other. The router's
certificate also names the hosts clients reach it by (``--hosts``), which clients check.

Keys are ECDSA P-256 (small, fast handshakes, what rustls prefers), written mode 0600. The
CA's key stays in ``DIR/ca.key``: keep it off the robots and actors' hosts; re-running with
the same ``--out`` reuses the CA, so new or rotated certificates are trusted by every peer
that already has ``ca.crt`` (docs/deploy.md, "Rotating certificates"). ``--passwords`` also
writes a random password per identity and the router's user:password dictionary.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import secrets
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from dgmem.common.errors import ConfigError
from dgmem.common.keys import check_name
from dgmem.common.security import ROLES, ROUTER

DAYS = 365
"""Default validity of a certificate (the CA gets ten times that)."""


@dataclass(frozen=True)
class Issued:
    """What one ``dgmem certs`` wrote."""

    out: Path
    identities: tuple[str, ...]
    reused_ca: bool
    config: Path
    """``DIR/secure.toml``: the config layer that turns TLS, auth and ACL on."""


def _write(path: Path, data: bytes, private: bool) -> None:
    """Write atomically; a private key is never readable by others, not even for a moment."""
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if private else 0o644)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)


def _key():  # noqa: ANN202 - cryptography's EllipticCurvePrivateKey
    from cryptography.hazmat.primitives.asymmetric import ec
    return ec.generate_private_key(ec.SECP256R1())


def _pem_key(key) -> bytes:  # noqa: ANN001
    from cryptography.hazmat.primitives import serialization
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _names(hosts: Iterable[str]) -> list:
    from cryptography import x509
    out: list = []
    for h in hosts:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            out.append(x509.DNSName(h))
    return out


def _load_ca(out: Path):  # noqa: ANN202
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization
    try:
        cert = x509.load_pem_x509_certificate((out / "ca.crt").read_bytes())
        key = serialization.load_pem_private_key((out / "ca.key").read_bytes(), None)
    except (OSError, ValueError, TypeError) as exc:
        raise ConfigError(f"{out}: ca.crt/ca.key exist but do not load ({exc}); move them "
                          f"away to start a new CA") from None
    return cert, key


def _new_ca(out: Path, now: datetime.datetime, days: int):  # noqa: ANN202
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import NameOID
    key = _key()
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "dgmem CA")])
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=10 * days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True,
                                         crl_sign=True, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                           critical=False)
            .sign(key, hashes.SHA256()))
    from cryptography.hazmat.primitives import serialization
    _write(out / "ca.key", _pem_key(key), private=True)
    _write(out / "ca.crt", cert.public_bytes(serialization.Encoding.PEM), private=False)
    return cert, key


def _leaf(out: Path, ident: str, ca_cert, ca_key, hosts: list[str],  # noqa: ANN001
          now: datetime.datetime, days: int) -> None:
    """``DIR/<ident>.crt`` and ``.key``: CN = ``ident``, usable as client and server (the
    router serves; everyone else connects), the router's also naming ``hosts``."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    key = _key()
    b = (x509.CertificateBuilder()
         .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, ident)]))
         .issuer_name(ca_cert.subject).public_key(key.public_key())
         .serial_number(x509.random_serial_number())
         .not_valid_before(now - datetime.timedelta(minutes=5))
         .not_valid_after(now + datetime.timedelta(days=days))
         .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
         .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH,
                                               ExtendedKeyUsageOID.SERVER_AUTH]),
                        critical=False)
         .add_extension(x509.SubjectAlternativeName(_names([ident, *hosts])), critical=False)
         .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
             ca_key.public_key()), critical=False))
    cert = b.sign(ca_key, hashes.SHA256())
    _write(out / f"{ident}.key", _pem_key(key), private=True)
    _write(out / f"{ident}.crt", cert.public_bytes(serialization.Encoding.PEM), private=False)


def _secure_toml(out: Path, actors: list[str], robots: list[str], robot_keys: list[str],
                 passwords: bool) -> str:
    """The config layer for every process of the stack (``--config DIR/secure.toml``):
    each process substitutes its own identity for ``{id}``."""
    import tomli_w
    d = out.resolve()
    transport: dict[str, object] = {
        "tls": {"ca": str(d / "ca.crt"), "cert": str(d / "{id}.crt"),
                "key": str(d / "{id}.key")}}
    if passwords:
        transport["auth"] = {"user": "{id}", "password_file": str(d / "{id}.password"),
                             "dictionary_file": str(d / "passwords.txt")}
    transport["acl"] = {"enabled": True, "actors": actors, "robots": robots,
                        "robot_keys": robot_keys}
    return ("# written by dgmem certs: TLS with mutual authentication, per-role access "
            "control\n" + tomli_w.dumps({"transport": transport}))


def issue(out: Path, actors: list[str], robots: list[str] = (),  # type: ignore[assignment]
          hosts: list[str] = (), roles: Iterable[str] = ROLES,  # type: ignore[assignment]
          days: int = DAYS, passwords: bool = False,
          robot_keys: list[str] = ()) -> Issued:  # type: ignore[assignment]
    """The CA (reused when ``out`` has one) and a certificate for every role and every id in
    ``actors`` and ``robots``; ``DIR/secure.toml`` names them. Overwrites those leaves, so
    re-running is rotation."""
    idents = [*roles, *actors, *robots]
    for ident in idents:
        check_name(ident, "identity")
    dup = sorted({i for i in idents if idents.count(i) > 1})
    if dup:
        raise ConfigError(f"identities given twice (or an actor named like a role): {dup}")
    if not 1 <= days <= 36500:
        raise ConfigError(f"--days must be in [1, 36500], got {days}")
    try:
        out.mkdir(parents=True, exist_ok=True)
        os.chmod(out, 0o700)
    except OSError as exc:
        raise ConfigError(f"cannot write certificates to {out}: {exc.strerror}") from None
    now = datetime.datetime.now(datetime.timezone.utc)
    reused = (out / "ca.crt").exists() and (out / "ca.key").exists()
    try:
        ca_cert, ca_key = _load_ca(out) if reused else _new_ca(out, now, days)
        for ident in idents:
            extra = ["localhost", "127.0.0.1", "::1", *hosts] if ident == ROUTER else []
            _leaf(out, ident, ca_cert, ca_key, extra, now, days)
        if passwords:
            table = []
            for ident in idents:
                pw = secrets.token_urlsafe(24)
                _write(out / f"{ident}.password", pw.encode() + b"\n", private=True)
                table.append(f"{ident}:{pw}\n")
            _write(out / "passwords.txt", "".join(table).encode(), private=True)
        config = out / "secure.toml"
        text = _secure_toml(out, actors, list(robots), list(robot_keys), passwords)
        _write(config, text.encode(), private=False)
    except OSError as exc:
        raise ConfigError(f"cannot write certificates to {out}: {exc.strerror}") from None
    return Issued(out, tuple(idents), reused, config)
