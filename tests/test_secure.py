"""A secure session (``vantage certs``, ``--secure``), with real processes: mTLS and the router's access list
let in only the session's own certificates, and nobody speaks for another camera."""
from __future__ import annotations

import datetime
import json
import subprocess
import threading
import time
from pathlib import Path

import pytest
import zenoh

import launcher
from conftest import ROOT
from launch.process import ChildProcess, start_bus, vantage_command
from launch.run import run
from launch.secure import config_path, write_session_dir
from protocol import certs, keys
from protocol.codec import encode
from protocol.messages import FVL, Envelope
from protocol.transport import Unreachable, client_config, open_session

SCENARIO = str(ROOT / "scenarios" / "multi_target_3cams.yaml")
CAMERAS = ["cam-1", "cam-2", "cam-3"]


@pytest.fixture(scope="module")
def session_dir(tmp_path_factory) -> Path:
    directory = tmp_path_factory.mktemp("tls")
    assert launcher.main(["certs", str(directory), "--scenario", SCENARIO]) == 0
    return directory


@pytest.fixture
def secure_router(session_dir):
    """``vantage bus --secure`` on a free port; yields its tls/ endpoint."""
    bus, endpoint = start_bus("--secure", str(session_dir), name="secure-bus", scheme="tls")
    try:
        yield endpoint
    finally:
        bus.stop()


def _placement(out: Path) -> tuple[dict, list]:
    result = json.loads((out / "result.json").read_text())
    return result, [(a["id"], a["position"], a["target"]) for a in result["agents"]]


def _client_file(directory: Path, name: str, tls: dict) -> Path:
    path = directory / f"{name}.json5"
    path.write_text(json.dumps({"transport": {"link": {"tls": tls}}}))
    return path


def test_a_secure_run_ends_as_a_plain_one(session_dir, tmp_path):
    assert run(SCENARIO, out=str(tmp_path / "plain"), seed=5) == 0
    assert run(SCENARIO, out=str(tmp_path / "secure"), seed=5, secure=str(session_dir)) == 0
    plain, plain_placement = _placement(tmp_path / "plain")
    secure, secure_placement = _placement(tmp_path / "secure")
    assert secure_placement == plain_placement
    assert secure["messages"]["by_type"] == plain["messages"]["by_type"]
    assert secure["invariants"]["ok"]
    assert (tmp_path / "secure" / "logs" / "bus.log").read_text().startswith("READY bus tls/127.0.0.1:")


def test_the_access_list_gives_each_camera_its_own_keys_only(session_dir):
    """Written for the router: a camera may send under its own sender part alone."""
    acl = json.loads((session_dir / "router.json5").read_text())["access_control"]
    assert acl["default_permission"] == "deny"
    rules = {rule["id"]: rule for rule in acl["rules"]}
    assert rules["cam-2/send"]["key_exprs"] == ["vantage/*/msg/*/cam-2", "vantage/*/msg/near/0/cam-2"]
    assert rules["cam-2/send"]["flows"] == ["ingress"] and rules["cam-2/send"]["messages"] == ["put"]
    mine = [p for p in acl["policies"] if p["subjects"] == ["cam-2"]][0]["rules"]
    assert all(rules[r]["key_exprs"] != ["vantage/**"] for r in mine)
    assert {s["id"]: s["cert_common_names"] for s in acl["subjects"]}["cam-2"] == ["cam-2"]


def _forged(session_id: str, k: int, on_key_of: str) -> tuple[str, bytes]:
    """An envelope claiming to come from cam-1, well formed, of this session, new (its msg_id is nobody's),
    on the key of a broadcast of the scenario's one camera entry (the local protocol's, protocol/keys.py)."""
    fvl = FVL(position=(0.1, 0.2, 1.0), target="Target1", visible=[1, 2, 3], inspected=[4, 5], utility=99.0)
    envelope = Envelope(msg_id=10**6 + k, sender="cam-1", receiver="*", session=session_id, round=k % 4, content=fvl)
    return keys.message(session_id, "*", on_key_of, group="0"), encode(envelope)


def _impersonate(endpoint: str, directory: Path, stop: threading.Event, sent: list[int]) -> None:
    """Holding cam-2's certificate, put envelopes claiming to be cam-1 on cam-1's keys and on cam-2's own."""
    with zenoh.open(client_config(endpoint, config_file=config_path(directory, "cam-2"))) as session:
        found = threading.Event()
        sessions: list[str] = []

        def on_token(sample):
            if sample.kind == zenoh.SampleKind.PUT:
                sessions.append(keys.session_of(str(sample.key_expr)))
                found.set()

        session.liveliness().declare_subscriber("vantage/*/alive/*", on_token, history=True)
        if not found.wait(120):
            return
        k = 0
        while not stop.is_set():
            session.put(*_forged(sessions[0], k, "cam-1" if k % 2 else "cam-2"))
            k += 1
            time.sleep(0.002)
        sent.append(k)


def _listen(endpoint: str, directory: Path, stop: threading.Event, ready: threading.Event, seen: dict) -> None:
    """With the launcher's certificate (it may read every message): what arrives under each sender part."""
    with zenoh.open(client_config(endpoint, config_file=config_path(directory, "launcher"))) as session:
        def on_sample(sample):
            payload = json.loads(sample.payload.to_bytes())
            if payload.get("msg_id", 0) >= 10**6:
                on_key = keys.sender_of(str(sample.key_expr))
                seen[on_key] = seen.get(on_key, 0) + 1

        session.declare_subscriber("vantage/*/msg/**", on_sample)
        ready.set()
        stop.wait(300)


def test_a_camera_cannot_speak_for_another(session_dir, secure_router, tmp_path):
    """cam-2's certificate, claiming cam-1: on cam-1's keys the router drops it, on its own keys every
    receiver drops it as impersonation and counts it; the run ends as it does alone."""
    assert run(SCENARIO, out=str(tmp_path / "alone"), connect=secure_router, secure=str(session_dir)) == 0
    stop, ready, sent, seen = threading.Event(), threading.Event(), [], {}
    threads = [threading.Thread(target=_listen, args=(secure_router, session_dir, stop, ready, seen), daemon=True),
               threading.Thread(target=_impersonate, args=(secure_router, session_dir, stop, sent), daemon=True)]
    for thread in threads:
        thread.start()
    assert ready.wait(30)  # subscribed before anything is forged
    try:
        code = run(SCENARIO, out=str(tmp_path / "attacked"), connect=secure_router, secure=str(session_dir))
    finally:
        stop.set()
        for thread in threads:
            thread.join(30)
    assert code == 0 and sent and sent[0] > 100
    assert seen.get("cam-2", 0) > 0  # the forgeries on cam-2's own keys went through the router
    assert seen.get("cam-1", 0) == 0  # those on cam-1's keys never left it
    alone, alone_placement = _placement(tmp_path / "alone")
    attacked, attacked_placement = _placement(tmp_path / "attacked")
    assert attacked_placement == alone_placement
    assert attacked["messages"]["by_type"] == alone["messages"]["by_type"]
    assert attacked["messages"]["dropped"]["impersonation"] > 0


def _refused(config: zenoh.Config, endpoint: str) -> bool:
    try:
        open_session(config, endpoint).close()
    except Unreachable:
        return True
    return False


def test_only_the_session_s_certificates_get_in(session_dir, secure_router, tmp_path):
    ca = str(session_dir / "ca.pem")
    assert not _refused(client_config(secure_router, config_file=config_path(session_dir, "cam-1")), secure_router)
    # no client certificate
    bare = _client_file(tmp_path, "bare", {"root_ca_certificate": ca, "enable_mtls": True})
    assert _refused(client_config(secure_router, config_file=bare), secure_router)
    # a certificate from another CA, named as a camera of the session
    other = tmp_path / "other"
    write_session_dir(other, CAMERAS)
    foreign = _client_file(other, "foreign", {"root_ca_certificate": ca, "enable_mtls": True,
                                              "connect_private_key": "cam-1-key.pem", "connect_certificate": "cam-1.pem"})
    assert _refused(client_config(secure_router, config_file=foreign), secure_router)
    # an expired certificate from the session's own CA
    authority = certs.load_authority(session_dir / "ca-key.pem", session_dir / "ca.pem")
    key, certificate = certs.issue(authority, "cam-1", not_before=datetime.datetime.now(datetime.timezone.utc)
                                   - datetime.timedelta(days=3), valid_days=1)
    certs.write_key(tmp_path / "old-key.pem", key)
    certs.write_certificate(tmp_path / "old.pem", certificate)
    expired = _client_file(tmp_path, "expired", {"root_ca_certificate": ca, "enable_mtls": True,
                                                 "connect_private_key": "old-key.pem", "connect_certificate": "old.pem"})
    assert _refused(client_config(secure_router, config_file=expired), secure_router)
    # plain TCP to the secure router's port
    plain = secure_router.replace("tls/", "tcp/")
    assert _refused(client_config(plain), plain)


def test_a_refused_agent_says_why_in_one_line_and_exits(session_dir, secure_router, tmp_path):
    other = tmp_path / "other"
    write_session_dir(other, CAMERAS)
    command = vantage_command("agent", "--scenario", SCENARIO, "--id", "cam-1", "--connect", secure_router,
                              "--session", "refused", "--secure", str(other))
    done = subprocess.run(command, capture_output=True, text=True, timeout=60)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 4
    assert lines and lines[-1].startswith("vantage: error: cannot join the router at " + secure_router)
    assert "another CA" in lines[-1] and "vantage certs --hosts" in lines[-1]
    assert "Traceback" not in done.stderr


def test_an_expired_certificate_of_its_own_is_named_before_connecting(session_dir, tmp_path):
    directory = tmp_path / "dir"
    write_session_dir(directory, CAMERAS)
    authority = certs.load_authority(directory / "ca-key.pem", directory / "ca.pem")
    key, certificate = certs.issue(authority, "cam-1", not_before=datetime.datetime.now(datetime.timezone.utc)
                                   - datetime.timedelta(days=3), valid_days=1)
    certs.write_key(directory / "cam-1-key.pem", key)
    certs.write_certificate(directory / "cam-1.pem", certificate)
    done = subprocess.run(vantage_command("run", SCENARIO, "--secure", str(directory), "--out", str(tmp_path / "out")),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.strip() == (f"vantage: error: {directory / 'cam-1.pem'}: --secure: expired on "
                                   f"{certificate.not_valid_after_utc:%Y-%m-%d %H:%M} UTC: make new ones with "
                                   f"vantage certs {directory} --scenario S")
    assert not (tmp_path / "out" / "result.json").exists()


def test_certs_writes_every_process_s_files(tmp_path):
    done = subprocess.run(vantage_command("certs", str(tmp_path / "tls"), "--scenario", SCENARIO, "--hosts",
                                          "10.0.0.5,cell-router"), capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    for name in ["router", "scene-server", "launcher", *CAMERAS]:
        assert certs.common_name(tmp_path / "tls" / f"{name}.pem") == name
        assert (tmp_path / "tls" / f"{name}-key.pem").stat().st_mode & 0o077 == 0
    from cryptography import x509

    router = x509.load_pem_x509_certificate((tmp_path / "tls" / "router.pem").read_bytes())
    names = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {str(ip) for ip in names.get_values_for_type(x509.IPAddress)} == {"127.0.0.1", "10.0.0.5"}
    assert set(names.get_values_for_type(x509.DNSName)) == {"localhost", "cell-router"}


def test_a_plain_endpoint_with_secure_is_refused(session_dir):
    done = subprocess.run(vantage_command("agent", "--scenario", SCENARIO, "--id", "cam-1", "--connect",
                                          "tcp/127.0.0.1:7447", "--secure", str(session_dir)),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.strip() == ("vantage: error: tcp/127.0.0.1:7447: --connect: a secure session is reached "
                                   "over tls/ only (e.g. tls/HOST:7447)")


def test_a_camera_left_out_of_the_access_list_is_told_so(session_dir, secure_router, tmp_path):
    """A certificate of the session's CA for a camera the router's list does not name: it connects, but
    may ask nothing; it ends at once with one line, not after a timeout."""
    import shutil

    later = tmp_path / "later"
    shutil.copytree(session_dir, later)
    write_session_dir(later, [*CAMERAS, "cam-4"])  # same CA; the running router keeps its list of three
    server = ChildProcess(vantage_command("scene-server", SCENARIO, "--connect", secure_router, "--session", "acl",
                                          "--secure", str(session_dir)), "scene-server")
    try:
        server.wait_ready(60)
        done = subprocess.run(vantage_command("agent", "--scenario", SCENARIO, "--agents", "4", "--id", "cam-4",
                                              "--connect", secure_router, "--session", "acl", "--secure", str(later)),
                              capture_output=True, text=True, timeout=60)
    finally:
        server.stop()
    assert done.returncode == 4
    assert done.stderr.strip().splitlines()[-1].startswith("vantage: error: scene server: no answer: nobody answers")
    assert "access list" in done.stderr and "Traceback" not in done.stderr


def test_a_bundle_holds_its_own_keys_only_and_a_camera_runs_from_it(session_dir, secure_router, tmp_path):
    """vantage certs --export: what one machine needs, nothing more; the camera given only that runs."""
    bundle = tmp_path / "bundle-B"
    done = subprocess.run(vantage_command("certs", str(session_dir), "--export", "cam-1", "--to", str(bundle)),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in bundle.iterdir()) == ["ca.pem", "cam-1-key.pem", "cam-1.json5", "cam-1.pem"]
    assert (bundle / "cam-1-key.pem").stat().st_mode & 0o077 == 0
    server = ChildProcess(vantage_command("scene-server", SCENARIO, "--agents", "1", "--connect", secure_router,
                                          "--session", "bundle", "--secure", str(session_dir)), "scene-server")
    try:
        server.wait_ready(60)
        agent = ChildProcess(vantage_command("agent", "--scenario", SCENARIO, "--agents", "1", "--id", "cam-1",
                                             "--connect", secure_router, "--session", "bundle", "--secure", str(bundle)),
                             "cam-1", log=tmp_path / "cam-1.log")
        try:
            final = json.loads(agent.wait_for("FINAL ", 120)[len("FINAL "):])
        finally:
            agent.stop()
    finally:
        server.stop()
    assert final["status"] == "final"


def test_an_export_of_a_name_that_is_not_there_is_one_line(session_dir, tmp_path):
    done = subprocess.run(vantage_command("certs", str(session_dir), "--export", "cam-1,cam-9", "--to",
                                          str(tmp_path / "b")), capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1 and "cam-9.pem" in done.stderr
    assert not (tmp_path / "b").exists()


def test_a_hand_started_router_has_the_lease_a_run_gives_its_own():
    import launcher
    from protocol.transport import lease_for
    from scene.scenario import default_liveness

    bus = launcher.build_parser().parse_args(["bus"])
    assert bus.lease_s == lease_for(default_liveness(1))  # a team of up to 64 cameras


def test_a_secure_sessions_events_go_through_its_access_list(session_dir, tmp_path):
    """A scenario's events in a secure session (thesis mode): the launcher's certificate puts them, the scene
    server hears them and announces the revision, the cameras follow it; every arrangement converged."""
    import yaml

    data = yaml.safe_load(Path(SCENARIO).read_text())
    data["scene"]["file"] = str((Path(SCENARIO).parent / data["scene"]["file"]).resolve())
    data["events"] = [{"kind": "move", "object": "Stool", "translate": [0.3, 0.0, 0.0], "rotate_deg": [0, 0, 30]},
                      {"kind": "remove", "object": "Cabinet"}]
    scenario = tmp_path / "events.yaml"
    scenario.write_text(yaml.safe_dump(data))
    assert run(str(scenario), out=str(tmp_path / "out"), seed=5, secure=str(session_dir)) == 0
    revisions = json.loads((tmp_path / "out" / "result.json").read_text())["revisions"]
    assert [r["scene_revision"] for r in revisions] == [0, 1, 2]
    assert all(r["converged"] and r["invariants"]["ok"] for r in revisions), revisions
    logs = [(tmp_path / "out" / "logs" / f"{camera}.log").read_text() for camera in CAMERAS]
    assert all("REVISION 2 taken" in log for log in logs)  # every camera heard the scene server's notices
