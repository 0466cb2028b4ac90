"""A secure session's directory, as ``vantage certs DIR`` writes it and ``--secure DIR`` reads it.

For each process of a session (``router``, ``scene-server``, ``launcher`` and every camera id) the
directory holds ``NAME.pem`` (its certificate, common name = NAME), ``NAME-key.pem`` (its key, mode 0600)
and ``NAME.json5`` (its Zenoh configuration: mTLS, and for the router the access-control list of
protocol/access.py). Beside them ``ca.pem`` and ``ca-key.pem``: kept so that certificates for more
cameras can be issued later by the same CA; the CA key belongs on the machine that runs ``vantage certs``
only. File names inside the configurations are relative to the directory, so it can be copied anywhere.
"""
from __future__ import annotations

import datetime
import json
import re
from pathlib import Path

from protocol.access import LAUNCHER, ROUTER, SCENE_SERVER, SERVICES, access_control
from scene.errors import InputError

CA_CERTIFICATE, CA_KEY = "ca.pem", "ca-key.pem"
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")
"""A camera id that can sit in a key expression and a certificate unchanged."""
ROUTER_HOSTS = ("127.0.0.1", "localhost")


def _tls(name: str, side: str) -> dict:
    return {"root_ca_certificate": CA_CERTIFICATE, "enable_mtls": True,
            f"{side}_private_key": f"{name}-key.pem", f"{side}_certificate": f"{name}.pem"}


def _config(name: str, camera_ids: list[str], groups: dict | None) -> dict:
    if name == ROUTER:
        return {"transport": {"link": {"tls": _tls(name, "listen")}},
                "access_control": access_control(camera_ids, groups)}
    return {"transport": {"link": {"tls": _tls(name, "connect")}}}


def _authority(directory: Path):
    from protocol import certs

    if (directory / CA_CERTIFICATE).is_file() and (directory / CA_KEY).is_file():
        return certs.load_authority(directory / CA_KEY, directory / CA_CERTIFICATE)
    authority = certs.new_authority()
    certs.write_key(directory / CA_KEY, authority.key)
    certs.write_certificate(directory / CA_CERTIFICATE, authority.certificate)
    return authority


def write_session_dir(directory: str | Path, camera_ids: list[str], hosts: list[str] = (),
                      scenario_file: str = "--scenario", groups: dict[str, tuple[str, list[str]]] | None = None) -> list[str]:
    """Keys, certificates and Zenoh configurations for every process of a session (the CA reused when the
    directory has one); the names of the processes, in the order written. ``groups``: see
    protocol/access.py (local protocol)."""
    from protocol import certs

    for camera_id in camera_ids:
        if camera_id in SERVICES or not _NAME.match(camera_id):
            raise InputError(scenario_file, "cameras.id", f"{camera_id!r} cannot name a certificate: use letters, "
                             f"digits, '.', '_' and '-', and none of {', '.join(SERVICES)}")
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        authority = _authority(directory)
        names = [*SERVICES, *camera_ids]
        for name in names:
            key, certificate = certs.issue(authority, name, [*ROUTER_HOSTS, *hosts] if name == ROUTER else ())
            certs.write_key(directory / f"{name}-key.pem", key)
            certs.write_certificate(directory / f"{name}.pem", certificate)
            (directory / f"{name}.json5").write_text(json.dumps(_config(name, camera_ids, groups), indent=2) + "\n")
    except OSError as error:
        raise InputError(directory, "DIR", f"cannot write the certificates: {error.strerror}") from None
    return names


def export_bundle(directory: str | Path, names: list[str], bundle: str | Path) -> list[Path]:
    """Copy what the processes ``names`` need on another machine into ``bundle``: the CA's certificate
    (never its key) and each one's certificate, key (mode 0600) and configuration; the files written.
    A bundle holds no key but its own processes': no camera on that machine can speak for another."""
    directory, bundle = Path(directory), Path(bundle)
    if directory.resolve() == bundle.resolve():
        raise InputError(bundle, "--to", "is the session's directory itself: give a new folder for the bundle")
    wanted = [CA_CERTIFICATE] + [f"{name}{suffix}" for name in names for suffix in (".pem", "-key.pem", ".json5")]
    missing = [file for file in wanted if not (directory / file).is_file()]
    if missing:
        raise InputError(directory, "--export", f"no {', '.join(missing)} here: names are those vantage certs wrote "
                         f"({', '.join(sorted(p.stem for p in directory.glob('*.json5')))})")
    try:
        bundle.mkdir(parents=True, exist_ok=True)
        written = []
        for file in wanted:
            target = bundle / file
            target.write_bytes((directory / file).read_bytes())
            if file.endswith("-key.pem"):
                target.chmod(0o600)
            written.append(target)
    except OSError as error:
        raise InputError(bundle, "--to", f"cannot write the bundle: {error.strerror}") from None
    return written


def config_path(directory: str | Path, name: str, check_expiry: bool = True) -> str:
    """The Zenoh configuration of process ``name`` in a secure session's directory, its certificate checked
    to be there and valid now (a clear line here, where the router would only refuse the connection).
    ``check_expiry`` False: the launcher checked it before starting this process (reading a certificate
    costs an agent 60 ms of CPU, 64 agents 4 s)."""
    directory = Path(directory).resolve()
    config, certificate = directory / f"{name}.json5", directory / f"{name}.pem"
    for path in (config, certificate, directory / f"{name}-key.pem", directory / CA_CERTIFICATE):
        if not path.is_file():
            raise InputError(path, "--secure", f"no such file: make the session's certificates with "
                             f"vantage certs {directory} --scenario S (with --agents N for more cameras)")
    if not check_expiry:
        return str(config)
    from protocol import certs

    try:
        expires = certs.expiry(certificate)
    except ValueError as error:
        raise InputError(certificate, "--secure", f"not a PEM certificate: {error}") from None
    if expires < datetime.datetime.now(datetime.timezone.utc):
        raise InputError(certificate, "--secure", f"expired on {expires:%Y-%m-%d %H:%M} UTC: make new ones "
                         f"with vantage certs {directory} --scenario S")
    return str(config)


def check_session_dir(directory: str | Path, camera_ids: list[str], with_router: bool) -> None:
    """Every file a secure run will need, checked before any process starts (InputError: exit 2)."""
    for name in ([ROUTER] if with_router else []) + [SCENE_SERVER, LAUNCHER, *camera_ids]:
        config_path(directory, name)
