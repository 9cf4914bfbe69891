"""Secure multi-host without a network: the [transport.tls/auth/acl] sub-tables of the config,
the router's access-control rules (``dgmem.common.security.acl``), the listen check, and the
certificates ``dgmem certs`` writes (``deploy/ops/certs.py``). Over real Zenoh:
tests/integration/test_security.py."""

from __future__ import annotations

import stat
from pathlib import Path

import pytest

from dgmem.common import security
from dgmem.common.config import config_docs, load_config
from dgmem.common.errors import ConfigError
from dgmem.ops.certs import issue

NS = "default"
P = f"dgmem/{NS}"


# -- the config ---------------------------------------------------------------------------------

def test_sub_tables_load_from_files_and_set_key_by_key(tmp_path: Path):
    f = tmp_path / "c.toml"
    f.write_text('[transport.tls]\nverify_name = false\n[transport.acl]\nactors = ["a0"]\n')
    cfg = load_config(f, ["transport.tls.ca=/x/ca.crt", "transport.tls.cert=/x/{id}.crt",
                          "transport.tls.key=/x/{id}.key"])
    tls = cfg.transport.tls
    assert (tls.ca, tls.cert, tls.key, tls.verify_name) == ("/x/ca.crt", "/x/{id}.crt",
                                                            "/x/{id}.key", False)
    assert cfg.transport.acl.actors == ["a0"] and cfg.transport.acl.enabled is False
    assert cfg.transport.namespace == "default"         # the rest of [transport] kept
    docs = {k for k, _, _ in config_docs(cfg)}
    assert {"transport.tls.ca", "transport.auth.password_file", "transport.acl.robot_keys"} <= docs
    assert "transport.tls" not in docs


@pytest.mark.parametrize("sets, match", [
    (["transport.tls.nope=1"], "unknown key transport.tls.nope"),
    (["transport.tls=1"], "transport.tls must be a table"),
    (["transport.tls.verify_name=3"], "transport.tls.verify_name must be true or false"),
    (["transport.tls.ca=/ca.crt"], "must be set together"),
    (["transport.auth.user={id}"], "transport.auth.user and transport.auth.password_file"),
    (["transport.acl.enabled=true"], "transport.acl.enabled needs identities"),
    (['transport.acl.actors=["a.b"]'], "transport.acl.actors must be ids"),
    (['transport.acl.robot_keys=["dgmem/x/**"]'], "outside dgmem/"),
])
def test_bad_security_settings_are_one_error_each(sets, match):
    with pytest.raises(ConfigError, match=match):
        load_config(None, sets)


def test_check_listen_refuses_beyond_loopback_without_tls():
    tr = load_config().transport
    for ok in ("tcp/127.0.0.1:7447", "tcp/localhost:7447", "tcp/[::1]:7447"):
        security.check_listen(tr, ok, insecure=False)
    for bad in ("tcp/0.0.0.0:7447", "tcp/192.168.1.10:7447", "tcp/[::]:7447"):
        with pytest.raises(ConfigError, match="without TLS.*--insecure"):
            security.check_listen(tr, bad, insecure=False)
        security.check_listen(tr, bad, insecure=True)


def test_with_tls_tcp_endpoints_are_opened_as_tls(tmp_path: Path):
    issue(tmp_path, [])
    tr = load_config(tmp_path / "secure.toml").transport
    assert security.endpoint_for(tr, "tcp/10.0.0.1:7447") == "tls/10.0.0.1:7447"
    assert security.endpoint_for(load_config().transport, "tcp/h:1") == "tcp/h:1"
    security.check_listen(tr, "tcp/0.0.0.0:7447", insecure=False)       # TLS: allowed
    got = security.link_settings(tr, "memory", listen=False)
    assert got["transport/link/tls/connect_certificate"] == str(tmp_path / "memory.crt")
    assert got["transport/link/tls/enable_mtls"] is True
    with pytest.raises(ConfigError, match="no identity"):
        security.link_settings(tr, None, listen=False)
    with pytest.raises(ConfigError, match="cannot read .*nobody.crt"):
        security.link_settings(tr, "nobody", listen=False)


# -- the access-control rules -------------------------------------------------------------------

def _acl(tmp_path: Path, *sets: str) -> dict:
    issue(tmp_path, ["a0", "a1"], passwords=True)
    return security.acl(load_config(tmp_path / "secure.toml", list(sets)).transport)


def _granted(acl: dict, subject: str, message: str, flow: str) -> set[str]:
    """Key expressions ``subject`` (a subject id) is allowed ``message`` on, in ``flow``."""
    rules = {r["id"]: r for r in acl["rules"]}
    out: set[str] = set()
    for pol in acl["policies"]:
        if subject in pol["subjects"]:
            for rid in pol["rules"]:
                r = rules[rid]
                if message in r["messages"] and flow in r["flows"]:
                    out |= set(r["key_exprs"])
    return out


def test_the_acl_denies_by_default_and_grants_each_role_its_job(tmp_path: Path):
    acl = _acl(tmp_path)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    ids = [r["id"] for r in acl["rules"]] + [s["id"] for s in acl["subjects"]]
    assert len(ids) == len(set(ids))                                 # Zenoh needs unique ids
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert subjects["actor-a0"]["cert_common_names"] == ["a0"]
    assert subjects["actor-a0"]["usernames"] == ["a0"]
    puts = {s: _granted(acl, s, "put", "ingress") for s in subjects}
    weights = {f"{P}/weights/announce", f"{P}/weights/chunk"}
    assert [s for s in subjects if puts[s] & weights] == ["learner"]
    assert puts["actor-a0"] == {f"{P}/obs/a0", f"{P}/metrics/actor/a0", f"{P}/house/a0"}
    assert f"{P}/goal/*" in puts["memory"]
    answer = {s for s in subjects if _granted(acl, s, "declare_queryable", "ingress")}
    assert answer == {"memory", "learner"}
    assert _granted(acl, "memory", "declare_queryable", "ingress") == {f"{P}/query/*"}
    assert _granted(acl, "learner", "declare_queryable", "ingress") == {f"{P}/weights/fetch"}
    for ro in ("recorder", "graph", "viewer", "supervisor"):
        assert puts[ro] == set(), ro
    assert _granted(acl, "actor-a0", "put", "egress") == {
        f"{P}/goal/a0", f"{P}/weights/announce", f"{P}/weights/chunk"}


def test_robot_topics_only_with_robot_keys(tmp_path: Path):
    acl = _acl(tmp_path, "transport.acl.robots=[\"tb4\"]",
               "transport.acl.robot_keys=[\"tb4/**\"]")
    assert _granted(acl, "robots", "put", "ingress") == {"tb4/**"}
    assert _granted(acl, "actor-a0", "put", "ingress") == {
        f"{P}/obs/a0", f"{P}/metrics/actor/a0", f"{P}/house/a0", "tb4/**"}
    assert not any("tb4/**" in _granted(acl, s, "put", "ingress")
                   for s in ("memory", "learner", "viewer"))


# -- dgmem certs -------------------------------------------------------------------------------

def test_certs_name_each_identity_and_keep_keys_private(tmp_path: Path):
    from cryptography import x509
    from cryptography.x509.oid import NameOID
    got = issue(tmp_path, ["a0"], hosts=["192.168.1.10", "hosta"], passwords=True)
    assert set(got.identities) == {*security.ROLES, "a0"} and not got.reused_ca
    ca = x509.load_pem_x509_certificate((tmp_path / "ca.crt").read_bytes())
    for ident in got.identities:
        cert = x509.load_pem_x509_certificate((tmp_path / f"{ident}.crt").read_bytes())
        cn = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
        assert cn == ident and cert.issuer == ca.subject
        cert.verify_directly_issued_by(ca)
        for private in (f"{ident}.key", f"{ident}.password"):
            assert stat.S_IMODE((tmp_path / private).stat().st_mode) == 0o600, private
    san = x509.load_pem_x509_certificate((tmp_path / "router.crt").read_bytes()) \
        .extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {"localhost", "hosta"} <= set(san.get_values_for_type(x509.DNSName))
    assert {"127.0.0.1", "192.168.1.10"} <= {str(a) for a in san.get_values_for_type(
        x509.IPAddress)}
    lines = (tmp_path / "passwords.txt").read_text().splitlines()
    assert sorted(line.split(":", 1)[0] for line in lines) == sorted(got.identities)
    assert stat.S_IMODE((tmp_path / "ca.key").stat().st_mode) == 0o600


def test_rerunning_keeps_the_ca_and_rotates_the_leaves(tmp_path: Path):
    issue(tmp_path, ["a0"])
    ca, old = (tmp_path / "ca.crt").read_bytes(), (tmp_path / "a0.crt").read_bytes()
    got = issue(tmp_path, ["a0", "a1"])
    assert got.reused_ca and (tmp_path / "ca.crt").read_bytes() == ca
    assert (tmp_path / "a0.crt").read_bytes() != old
    assert load_config(got.config).transport.acl.actors == ["a0", "a1"]


def test_dgmem_certs_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys):
    from dgmem.cli import main
    assert main(["certs", "--out", str(tmp_path / "c"), "--actors", "memory"]) == 2
    assert "memory" in capsys.readouterr().err
    assert main(["certs", "--out", str(tmp_path / "c"), "--actors", "a.b"]) == 2
    assert main(["certs", "--out", str(tmp_path / "c"), "--robots", "tb4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(e.startswith("dgmem: error: ") for e in err), err
    assert main(["certs", "--out", str(tmp_path / "c"), "--actors", "a0,a1"]) == 0
    assert (tmp_path / "c" / "a1.crt").exists()


def test_a_missing_certificate_is_a_config_error_before_any_network(tmp_path: Path, capsys):
    """``dgmem graph`` (identity graph) with a certificate path that does not exist: one
    line naming the file, exit 2 (not 'no stack answered', exit 1), whether or not a router
    is running."""
    from dgmem.cli import main
    issue(tmp_path, [])
    rc = main(["graph", "stats", "--config", str(tmp_path / "secure.toml"), "--set",
               f"transport.tls.cert={tmp_path}/nope/{{id}}.crt", "--set",
               "transport.router=tcp/127.0.0.1:9"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "nope/graph.crt" in err[0], err
