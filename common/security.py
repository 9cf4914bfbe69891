"""Who may connect and what each may do: Zenoh TLS with mutual authentication, user/password
authentication and the router's access control, all from ``[transport.tls]``,
``[transport.auth]`` and ``[transport.acl]`` (docs/deploy.md, "Secure multi-host").

Identities are per process. Each process presents its own certificate (and user name); its
common name is its *identity*: a role of :data:`ROLES` or an actor id. ``{id}`` in a path or
user name of the config becomes that identity, so one config file serves a whole stack.

The router enforces :func:`acl`: everything is denied but what a role needs for its job
(an actor puts only ``obs/<its id>``, ``house/<its id>``, its own metrics and liveliness
token, reads its goals
and the weights; only the learner puts weights; only the memory answers graph queries and
puts goals; the recorder, ``dgmem graph``, viewers and the supervisor only read). Rules are
written for the router's two directions: what a client may send it (ingress) and what the
router may pass on to that client (egress), so a denied put is dropped at the router and a
denied queryable is never asked.
"""

from __future__ import annotations

import ipaddress
from pathlib import Path
from typing import Any

from dgmem.common import keys
from dgmem.common.config import TransportConfig
from dgmem.common.errors import ConfigError

ROUTER = "router"
MEMORY = "memory"
LEARNER = "learner"
RECORDER = "recorder"
SUPERVISOR = "supervisor"
GRAPH = "graph"
VIEWER = "viewer"
ROLES = (ROUTER, MEMORY, LEARNER, RECORDER, SUPERVISOR, GRAPH, VIEWER)
"""Identities that are roles; every other identity is an actor id or a robot driver."""

PUT = "put"
SUB = "declare_subscriber"
QUERY = "query"
REPLY = "reply"
QUERYABLE = "declare_queryable"
TOKEN = "liveliness_token"
LV_SUB = "declare_liveliness_subscriber"
LV_QUERY = "liveliness_query"


def tls_enabled(cfg: TransportConfig) -> bool:
    return bool(cfg.tls.ca)


def secured(cfg: TransportConfig) -> bool:
    """TLS with client certificates is on (what a router beyond loopback needs)."""
    return tls_enabled(cfg)


def _subst(text: str, identity: str | None, what: str) -> str:
    if "{id}" not in text:
        return text
    if not identity:
        raise ConfigError(f"{what} = {text!r} names '{{id}}' but this process has no identity")
    return text.replace("{id}", keys.check_name(identity, "identity"))


def _file(text: str, identity: str | None, what: str) -> str:
    """A configured path with ``{id}`` substituted; one line if it is not a readable file."""
    path = Path(_subst(text, identity, what)).expanduser()
    try:
        with open(path, "rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise ConfigError(f"{what}: cannot read {path}: {exc.strerror}") from None
    return str(path.resolve())


def endpoint_for(cfg: TransportConfig, endpoint: str) -> str:
    """``endpoint`` as this config opens it: with TLS on, ``tcp/H:P`` is ``tls/H:P`` (plain
    TCP is never opened beside TLS); otherwise unchanged."""
    if tls_enabled(cfg) and endpoint.startswith("tcp/"):
        return "tls/" + endpoint[len("tcp/"):]
    return endpoint


def is_loopback(endpoint: str) -> bool:
    """Whether ``proto/HOST:PORT`` listens on loopback only (``localhost`` included)."""
    rest = endpoint.split("/", 1)[-1]
    host = rest.rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_listen(cfg: TransportConfig, endpoint: str, insecure: bool) -> None:
    """A router may listen beyond loopback only with TLS (or when told ``insecure``): one
    line naming why, before anything is opened."""
    if insecure or tls_enabled(cfg) or is_loopback(endpoint):
        return
    raise ConfigError(f"refusing to listen on {endpoint} without TLS: anyone who reaches it "
                      f"could publish weights, add nodes or drive the robots; set "
                      f"[transport.tls] (dgmem certs) or pass --insecure")


def link_settings(cfg: TransportConfig, identity: str | None,
                  listen: bool) -> dict[str, Any]:
    """Zenoh config entries (``path`` -> value) for TLS and user/password, for a router
    (``listen``) or a client, presenting ``identity``'s certificate and credentials."""
    out: dict[str, Any] = {}
    t = cfg.tls
    if t.ca:
        if not (t.cert and t.key):
            raise ConfigError("transport.tls.ca is set: transport.tls.cert and "
                              "transport.tls.key are needed too (mutual TLS)")
        ca = _file(t.ca, identity, "transport.tls.ca")
        cert = _file(t.cert, identity, "transport.tls.cert")
        key = _file(t.key, identity, "transport.tls.key")
        base = "transport/link/tls/"
        out[base + "root_ca_certificate"] = ca
        out[base + "enable_mtls"] = True
        out[base + "verify_name_on_connect"] = bool(t.verify_name)
        out[base + "close_link_on_expiration"] = True
        side = "listen" if listen else "connect"
        out[base + f"{side}_certificate"] = cert
        out[base + f"{side}_private_key"] = key
    elif t.cert or t.key:
        raise ConfigError("transport.tls.cert/key are set without transport.tls.ca (the CA "
                          "that checks the other side): set all three")
    a = cfg.auth
    if listen:
        if a.dictionary_file:
            out["transport/auth/usrpwd/dictionary_file"] = _file(
                a.dictionary_file, identity, "transport.auth.dictionary_file")
    elif a.user:
        if not a.password_file:
            raise ConfigError("transport.auth.user is set: transport.auth.password_file is "
                              "needed too")
        pw_path = _file(a.password_file, identity, "transport.auth.password_file")
        password = Path(pw_path).read_text().strip()
        if not password:
            raise ConfigError(f"transport.auth.password_file {pw_path} is empty")
        out["transport/auth/usrpwd/user"] = _subst(a.user, identity, "transport.auth.user")
        out["transport/auth/usrpwd/password"] = password
    return out


# -- access control ---------------------------------------------------------------------------

class _Rules:
    """Builds Zenoh ACL rules, subjects and policies: one policy per identity group."""

    def __init__(self, learn: list[str]) -> None:
        self.learn = learn
        self.rules: list[dict[str, Any]] = []
        self.subjects: list[dict[str, Any]] = []
        self.policies: list[dict[str, Any]] = []

    def rule(self, rid: str, messages: list[str], flow: str, key_exprs: list[str]) -> str:
        self.rules.append({"id": rid, "messages": messages, "flows": [flow],
                           "permission": "allow", "key_exprs": key_exprs})
        return rid

    def grant(self, sid: str, subject: dict[str, Any], grants: list[tuple[str, list[str]]]
              ) -> None:
        """``subject`` may do each of ``grants``: (verb, key expressions), the verbs
        put, read, query, answer, token, watch (liveliness), and learn (hear of others'
        subscribers and queryables; every subject may, on the namespace)."""
        ids = []
        for n, (verb, kes) in enumerate([("learn", self.learn), *grants]):
            r = f"{sid}-{n}-{verb}"
            if verb == "put":
                ids.append(self.rule(r + "-in", [PUT], "ingress", kes))
            elif verb == "read":
                ids.append(self.rule(r + "-in", [SUB], "ingress", kes))
                ids.append(self.rule(r + "-out", [PUT], "egress", kes))
            elif verb == "query":
                ids.append(self.rule(r + "-in", [QUERY], "ingress", kes))
                ids.append(self.rule(r + "-out", [REPLY], "egress", kes))
            elif verb == "answer":
                ids.append(self.rule(r + "-in", [QUERYABLE, REPLY], "ingress", kes))
                ids.append(self.rule(r + "-out", [QUERY], "egress", kes))
            elif verb == "token":
                ids.append(self.rule(r + "-in", [TOKEN], "ingress", kes))
            elif verb == "learn":
                ids.append(self.rule(r + "-out", [SUB, QUERYABLE], "egress", kes))
            elif verb == "watch":
                ids.append(self.rule(r + "-in", [LV_SUB, LV_QUERY], "ingress", kes))
                ids.append(self.rule(r + "-out", [TOKEN], "egress", kes))
            else:  # pragma: no cover - a programming error
                raise ValueError(verb)
        self.subjects.append({"id": sid, **subject})
        self.policies.append({"id": sid, "rules": ids, "subjects": [sid]})


def _subject(cfg: TransportConfig, names: list[str]) -> dict[str, Any]:
    """Match ``names`` by certificate common name (TLS on) and by user name (auth on)."""
    out: dict[str, Any] = {}
    if tls_enabled(cfg):
        out["cert_common_names"] = names
    if cfg.auth.dictionary_file:
        out["usernames"] = names
    if not out:
        raise ConfigError("transport.acl.enabled needs identities: transport.tls (certificate "
                          "names) and/or transport.auth.dictionary_file (user names)")
    return out


def acl(cfg: TransportConfig) -> dict[str, Any]:
    """The router's ``access_control`` section: default deny, each role's grants."""
    ns = cfg.namespace
    p = f"{keys.ROOT}/{keys.check_name(ns, 'namespace')}"
    mine = {role: [f"{p}/alive/{role}/*"] for role in ROLES}
    # a publisher sends only once it has heard of a matching subscriber (and a querier of a
    # queryable): every identity may hear of the subscriptions and queryables in the
    # namespace and on the robot topics, which tells it no data. The router's rules match a
    # declaration only when a rule's key expression includes it, so the memory's obs/* and the
    # recorder's ** need this.
    robot_keys = list(cfg.acl.robot_keys)
    r = _Rules([keys.everything(ns), *robot_keys])
    r.grant(MEMORY, _subject(cfg, [MEMORY]), [
        ("read", [keys.obs_all(ns)]),
        ("answer", [f"{p}/query/*"]),
        ("put", [f"{p}/goal/*", keys.rollout(ns), keys.imitation(ns), keys.graph_changes(ns),
                 f"{p}/metrics/memory/*"]),
        ("token", mine[MEMORY]), ("watch", [keys.alive_all(ns)])])
    r.grant(LEARNER, _subject(cfg, [LEARNER]), [
        ("read", [keys.rollout(ns), keys.imitation(ns)]),
        ("answer", [keys.weights_fetch(ns)]),
        ("put", [keys.weights_announce(ns), keys.weights_chunks(ns),
                 f"{p}/metrics/learner/*"]),
        ("token", mine[LEARNER]), ("watch", [keys.alive_all(ns)])])
    r.grant(RECORDER, _subject(cfg, [RECORDER]), [("read", [keys.everything(ns)]),
                                                  ("token", mine[RECORDER])])
    r.grant(SUPERVISOR, _subject(cfg, [SUPERVISOR]), [
        ("read", [keys.metrics_all(ns)]), ("watch", [keys.alive_all(ns)])])
    r.grant(GRAPH, _subject(cfg, [GRAPH]), [("query", [f"{p}/query/*"])])
    r.grant(VIEWER, _subject(cfg, [VIEWER]), [
        ("read", [keys.everything(ns)]), ("query", [f"{p}/query/*"]),
        ("watch", [keys.alive_all(ns)])])
    for actor in cfg.acl.actors:
        keys.check_name(actor, "transport.acl.actors entry")
        grants = [
            ("put", [keys.obs(ns, actor), keys.metrics(ns, "actor", actor),
                     keys.house(ns, actor)]),
            ("read", [keys.goal(ns, actor), keys.weights_announce(ns),
                      keys.weights_chunks(ns)]),
            ("query", [keys.weights_fetch(ns)]),
            ("token", [keys.alive(ns, "actor", actor)])]
        if robot_keys:        # an actor may drive a robot: commands, e-stops, its token
            grants += [("put", robot_keys), ("read", robot_keys), ("token", robot_keys),
                       ("watch", robot_keys)]
        r.grant(f"actor-{actor}", _subject(cfg, [actor]), grants)
    if cfg.acl.robots:
        if not robot_keys:
            raise ConfigError("transport.acl.robots needs transport.acl.robot_keys (the key "
                              "expressions the robots' topics live under)")
        for robot in cfg.acl.robots:
            keys.check_name(robot, "transport.acl.robots entry")
        r.grant("robots", _subject(cfg, list(cfg.acl.robots)), [
            ("put", robot_keys), ("read", robot_keys), ("watch", robot_keys),
            ("token", robot_keys)])
    return {"enabled": True, "default_permission": "deny", "rules": r.rules,
            "subjects": r.subjects, "policies": r.policies}
