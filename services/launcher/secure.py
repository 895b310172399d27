"""``edgetrace secure init DIR``: the secrets and zenoh configurations of a bus with TLS, user/password
authentication and access control, made on this machine (nothing private is ever committed).

DIR gets a private CA (its key is not kept: run ``init`` again to re-issue everything), the router's TLS
certificate, one random password per identity and, per identity, a folder to mount into that service:

    DIR/router/       router.json5 (deploy/zenoh/router.json5: the ACL), router.pem, router-key.pem,
                      passwords.txt (the user:password dictionary), ca.pem
    DIR/<identity>/   zenoh.json5 (client: trusts ca.pem, logs in as <identity>), ca.pem

Identities: coordinator (writes models, drives the arm), model, pins, rig (sim or arm bridge), tool
(lists, reads, predicts and exports models; watches runs). Every file holding a secret is mode 0600.
"""

from __future__ import annotations

import argparse
import datetime as dt
import ipaddress
import json
import os
import secrets
import shutil
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from edgetrace.shared.errors import ConfigError, EdgetraceError
from edgetrace.shared.locations import ROUTER_ACL

if TYPE_CHECKING:  # cryptography is needed only to make a setup, not to use one
    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.hazmat.primitives.asymmetric.types import CertificatePublicKeyTypes

ROUTER_CONFIG = ROUTER_ACL  # deploy/zenoh/router.json5, shipped inside the package
IDENTITIES = ("coordinator", "model", "pins", "rig", "tool", "view")
SERVICE_IDENTITY = {
    "model": "model", "pins": "pins", "sim": "rig", "arm": "rig", "coordinator": "coordinator",
    "rig-check": "tool",
    "view": "view",
}
DEFAULT_HOSTS = ("router", "localhost", "127.0.0.1", "::1")
CLIENT_CONFIG = "zenoh.json5"
DEFAULT_DAYS = 825


def init(folder: Path, hosts: Sequence[str] = DEFAULT_HOSTS, days: int = DEFAULT_DAYS, *,
         force: bool = False, owner: int | None = None) -> dict[str, Path]:
    """Write the secure setup into ``folder``; return each identity's config file (and the router's).
    Refuses a folder that already holds one unless ``force``. ``owner``: a uid to give the folders to (the
    containers' user; needs the right to chown)."""
    if days < 1:
        raise ConfigError(f"days must be at least 1; got {days}", field="days")
    if not hosts:
        raise ConfigError("the router certificate needs at least one host name or address", field="host")
    if (folder / "router").exists() and not force:
        raise ConfigError(f"{folder} already holds a secure setup; pass --force to replace it (every "
                          f"identity then needs its new config)")
    _check_crypto()
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric import ec

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_cert = _certificate(ca_key.public_key(), ca_key, "edgetrace bus CA", None, days, ca=True)
    key = ec.generate_private_key(ec.SECP256R1())
    cert = _certificate(key.public_key(), ca_key, "router", ca_cert, days, hosts=hosts)
    pem = serialization.Encoding.PEM
    ca_pem = ca_cert.public_bytes(pem)
    passwords = {identity: secrets.token_urlsafe(24) for identity in IDENTITIES}

    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    router = _fresh(folder / "router")
    shutil.copyfile(ROUTER_CONFIG, router / "router.json5")
    (router / "router.pem").write_bytes(cert.public_bytes(pem))
    key_pem = key.private_bytes(pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    _private(router / "router-key.pem", key_pem)
    _private(router / "passwords.txt", "".join(f"{u}:{p}\n" for u, p in passwords.items()).encode())
    (router / "ca.pem").write_bytes(ca_pem)
    written = {"router": router / "router.json5"}
    for identity, password in passwords.items():
        home = _fresh(folder / identity)
        (home / "ca.pem").write_bytes(ca_pem)
        _private(home / CLIENT_CONFIG, client_config(identity, password).encode())
        written[identity] = home / CLIENT_CONFIG
    if owner is not None:
        _give(folder, owner)
    return written


def _give(folder: Path, uid: int) -> None:
    """chown ``folder`` and everything in it to ``uid`` (group unchanged)."""
    try:
        for path in [folder, *sorted(folder.rglob("*"))]:
            os.chown(path, uid, -1)
    except PermissionError as exc:
        raise ConfigError(f"cannot give {folder} to uid {uid} ({exc.strerror}): run as root, or chown it "
                          f"yourself: sudo chown -R {uid} {folder}", field="owner") from None


def client_config(identity: str, password: str, connect: Iterable[str] = ("tls/router:7447",)) -> str:
    """A zenoh client configuration (JSON5) that trusts ``ca.pem`` beside it and logs in as ``identity``."""
    doc = {
        "mode": "client",
        "connect": {"endpoints": list(connect)},
        "transport": {
            "link": {"tls": {"root_ca_certificate": "ca.pem", "verify_name_on_connect": True}},
            "auth": {"usrpwd": {"user": identity, "password": password}},
        },
    }
    head = (f"// zenoh client configuration of identity {identity!r}, written by 'edgetrace secure init'.\n"
            "// Private: it holds this identity's password. Paths are relative to this file's folder;\n"
            "// EDGETRACE_ZENOH_CONNECT overrides the endpoint (tls/router:7447 in compose).\n")
    return head + json.dumps(doc, indent=2) + "\n"


def config_for(folder: Path, service: str) -> Path:
    """The client config a compose service uses in the secure setup ``folder``."""
    identity = SERVICE_IDENTITY.get(service)
    if identity is None:
        raise ConfigError(f"service {service!r} has no identity in the secure setup "
                          f"(known: {sorted(SERVICE_IDENTITY)})", field="service")
    return identity_config(folder, identity)


def router_config(folder: Path) -> Path:
    """``folder/router/router.json5``, checked to exist."""
    path = folder / "router" / "router.json5"
    if not path.is_file():
        raise ConfigError(f"{path} does not exist: run 'edgetrace secure init {folder}' first")
    return path


def identity_config(folder: Path, identity: str) -> Path:
    """``folder/<identity>/zenoh.json5``, checked to exist (``edgetrace secure init`` writes it)."""
    path = folder / identity / CLIENT_CONFIG
    if not path.is_file():
        raise ConfigError(f"{path} does not exist: run 'edgetrace secure init {folder}' first")
    return path


def _certificate(public_key: CertificatePublicKeyTypes, signer: ec.EllipticCurvePrivateKey, name: str,
                 issuer: x509.Certificate | None, days: int, *, ca: bool = False,
                 hosts: Sequence[str] = ()) -> x509.Certificate:
    """A certificate for ``name`` signed by ``signer``: a CA (self-signed when ``issuer`` is None), or a
    TLS server for ``hosts``."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = dt.datetime.now(dt.UTC)
    builder = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(issuer.subject if issuer is not None else subject)
        .public_key(public_key)
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=ca, path_length=0 if ca else None), critical=True)
    )
    if ca:
        usage = x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                              content_commitment=False, key_encipherment=False, data_encipherment=False,
                              key_agreement=False, encipher_only=False, decipher_only=False)
        builder = builder.add_extension(usage, critical=True)
    else:
        names = x509.SubjectAlternativeName([_san(h) for h in hosts])
        builder = builder.add_extension(names, critical=False)
        server = x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH])
        builder = builder.add_extension(server, critical=False)
    return builder.sign(signer, hashes.SHA256())


def _san(host: str) -> x509.GeneralName:
    """An IP address or a DNS name for the certificate's subject alternative names."""
    from cryptography import x509

    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)


def _check_crypto() -> None:
    """Raise a ConfigError saying how to install ``cryptography`` when it is missing."""
    try:
        import cryptography  # noqa: F401
    except ImportError:
        raise ConfigError("edgetrace secure init needs the 'cryptography' package: "
                          "pip install 'edgetrace[secure]'") from None


def _fresh(path: Path) -> Path:
    if path.exists():
        shutil.rmtree(path)
    path.mkdir(mode=0o700)
    return path


def _private(path: Path, data: bytes) -> None:
    """Write ``data`` to a file only its owner can read (created so, never widened)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as out:
        out.write(data)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", choices=["init"], help="init: make a CA, certificates, passwords, configs")
    parser.add_argument("dir", type=Path, help="folder to write (e.g. .edgetrace/secure)")
    parser.add_argument("--host", action="append", default=[],
                        help=f"another name or address of the router for its certificate, e.g. the rig "
                             f"computer's (repeatable; always: {', '.join(DEFAULT_HOSTS)})")
    parser.add_argument("--days", type=int, default=DEFAULT_DAYS, help="certificate lifetime (days)")
    parser.add_argument("--force", action="store_true", help="replace an existing setup in DIR")
    parser.add_argument("--owner", type=int, default=None, metavar="UID",
                        help="give DIR to this uid, e.g. 10001 (the compose images' user)")


def run(args: argparse.Namespace) -> int:
    try:
        hosts = tuple(dict.fromkeys([*DEFAULT_HOSTS, *args.host]))
        written = init(args.dir, hosts, args.days, force=args.force, owner=args.owner)
    except (EdgetraceError, OSError) as exc:
        print(f"edgetrace secure init: {exc}", file=sys.stderr)
        return 1
    for identity, path in written.items():
        print(f"{identity:12s} {path}")
    print(f"secure bus set up in {args.dir}: edgetrace up --secure {args.dir}, or "
          f"EDGETRACE_SECURE_DIR={args.dir} docker compose -f compose.yaml -f compose.secure.yaml up")
    return 0
