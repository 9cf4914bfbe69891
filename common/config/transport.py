"""[transport]: the Zenoh sessions, with TLS, authentication and access control."""

from __future__ import annotations

import re
from dataclasses import dataclass

from dgmem.common.config.schema import Checks, doc

# a Zenoh endpoint: protocol/address, e.g. tcp/127.0.0.1:7447, udp/[::1]:7447, unixsock-stream/x
_ENDPOINT = re.compile(r"[a-z][a-z0-9-]*/\S+")
_KEY_CHUNK = re.compile(r"[A-Za-z0-9_-]{1,64}")     # dgmem.common.keys.check_name's rule
_KEY_EXPR = re.compile(r"[^/*$?#\s]+(/([^/*$?#\s]+|\*|\*\*))*")    # chunks, * and **


@dataclass(frozen=True)
class TlsConfig:
    """``[transport.tls]``: Zenoh over TLS with mutual authentication (common/security.py,
    docs/deploy.md "Secure multi-host"); ``dgmem certs`` writes these files."""

    ca: str = doc("PEM certificate of the CA that signed every peer's certificate; '' = no "
                  "TLS (plain TCP, for loopback only)")
    cert: str = doc("this process's PEM certificate, whose common name is its identity (a "
                    "role or actor id); '{id}' in the path becomes that identity")
    key: str = doc("this process's PEM private key ('{id}' as in cert)")
    verify_name: bool = doc("clients check that the router's certificate names the host they "
                            "connect to (Zenoh verify_name_on_connect)")


@dataclass(frozen=True)
class AuthConfig:
    """``[transport.auth]``: Zenoh user/password authentication, on its own or beside TLS."""

    user: str = doc("user name this process logs in with ('{id}': its identity); '' = none")
    password_file: str = doc("file holding that user's password (kept out of the config and "
                             "run directory; '{id}' as in user)")
    dictionary_file: str = doc("router: file of user:password lines it accepts; '' = no "
                               "user/password check")


@dataclass(frozen=True)
class AclConfig:
    """``[transport.acl]``: the router's access control, each role only its job
    (common/security.py)."""

    enabled: bool = doc("router: deny everything but each identity's rules (needs TLS or "
                        "auth to know who is who)")
    actors: list[str] = doc("router: actor ids allowed to act, each only as itself "
                            "(obs/<id>, metrics, goal/<id>, weights)")
    robots: list[str] = doc("router: identities of robot drivers and ROS bridges (robot "
                            "topics only)")
    robot_keys: list[str] = doc("router: key expressions the robots' topics live under, e.g. "
                                "'tb4/**' (actors and robot drivers may use them)")


@dataclass(frozen=True)
class TransportConfig:
    """Zenoh sessions of every process; docs/protocol.md and docs/deploy.md."""

    namespace: str = doc("key expressions live under dgmem/<namespace>/...")
    router: str = doc("endpoint the embedded router listens on (127.0.0.1 only by default)")
    connect: str = doc("join an existing router at this endpoint instead of starting one")
    multicast_scouting: bool = doc("Zenoh multicast scouting; off so nothing leaves the machine")
    max_message_bytes: int = doc("largest accepted message; bigger ones are dropped and counted")
    chunk_bytes: int = doc("weights travel in chunks of at most this size")
    weights_dtype: str = doc("dtype of broadcast weights: float16 (half the bytes; the actor "
                             "casts back to float32) or float32 (bit-exact)")
    weights_window: int = doc("an actor drops (and counts) a weights version announced more "
                              "than this many versions ahead of the one it runs")
    queue_size: int = doc("bounded receive queue per subscriber; the service loop drains it")
    queue_bytes: int = doc("the same queue's bound in payload bytes; messages beyond either "
                           "bound are dropped and counted (queue_full)")
    jpeg_quality: int = doc("JPEG quality of the camera image in each obs message (1-100)")
    tls: TlsConfig = doc("[transport.tls]: TLS with mutual authentication")
    auth: AuthConfig = doc("[transport.auth]: user/password authentication")
    acl: AclConfig = doc("[transport.acl]: the router's access control")

    def problems(self) -> list[str]:
        """[transport]: the Zenoh sessions."""
        c = Checks("transport", self)
        if not _KEY_CHUNK.fullmatch(self.namespace):
            c.fail(f"transport.namespace must be 1-64 letters, digits, '-' or '_', "
                   f"got {self.namespace!r}")
        if not _ENDPOINT.fullmatch(self.router):
            c.fail(f"transport.router must be a Zenoh endpoint like tcp/127.0.0.1:7447, "
                   f"got {self.router!r}")
        if self.connect and not _ENDPOINT.fullmatch(self.connect):
            c.fail(f"transport.connect must be empty or a Zenoh endpoint like tcp/10.0.0.2:7447, "
                   f"got {self.connect!r}")
        c.at_least(1024, "max_message_bytes")
        c.at_least(1, "chunk_bytes", "queue_size", "weights_window")
        if self.queue_bytes < self.max_message_bytes:
            c.fail(f"transport.queue_bytes ({self.queue_bytes}) must be at least "
                   f"transport.max_message_bytes ({self.max_message_bytes}) or the largest message "
                   f"never fits a queue")
        if self.chunk_bytes >= self.max_message_bytes:
            c.fail(f"transport.chunk_bytes ({self.chunk_bytes}) must be below "
                   f"transport.max_message_bytes ({self.max_message_bytes}) or weight chunks are "
                   f"dropped")
        c.one_of("weights_dtype", ("float16", "float32"))
        if not 1 <= self.jpeg_quality <= 100:
            c.fail(f"transport.jpeg_quality must be in 1..100, got {self.jpeg_quality}")
        t, a, acl = self.tls, self.auth, self.acl
        if bool(t.ca) != bool(t.cert) or bool(t.ca) != bool(t.key):
            c.fail("transport.tls.ca, cert and key must be set together (mutual TLS) or all be "
                   f"empty, got ca={t.ca!r} cert={t.cert!r} key={t.key!r}")
        if bool(a.user) != bool(a.password_file):
            c.fail("transport.auth.user and transport.auth.password_file must be set together, "
                   f"got user={a.user!r} password_file={a.password_file!r}")
        if acl.enabled and not (t.ca or a.dictionary_file):
            c.fail("transport.acl.enabled needs identities: transport.tls (certificate names) or "
                   "transport.auth.dictionary_file (user names)")
        for name in ("actors", "robots"):
            bad = [v for v in getattr(acl, name) if not _KEY_CHUNK.fullmatch(v)]
            if bad:
                c.fail(f"transport.acl.{name} must be ids of 1-64 letters, digits, '-' or '_', "
                       f"got {bad}")
        bad = [v for v in acl.robot_keys if not _KEY_EXPR.fullmatch(v) or v.startswith("dgmem/")]
        if bad:
            c.fail(f"transport.acl.robot_keys must be key expressions outside dgmem/ like "
                   f"'tb4/**', got {bad}")
        return c.errs
