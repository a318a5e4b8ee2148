"""A node's Zenoh settings as a zenoh.Config, and the checks of what a user gives for Zenoh (an
endpoint, a key expression), each a ValueError naming the flag: zenoh itself accepts many a wrong
string and then retries it for ever, silently.

Imported when a node's Zenoh config is built (``NodeConfig.zenoh()``) or a key expression setting is
checked, never by ``services.settings`` itself: reading settings loads no zenoh.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from pathlib import Path

import zenoh

_RUST_LOCATION = re.compile(r"\s+at /\S+\.rs:\d+\.?")
_JSON5_MESSAGE = re.compile(r'msg: "(.*?)"')


def zenoh_reason(exc: Exception) -> str:
    """A zenoh error as one line, without the Rust source locations zenoh appends."""
    text = _RUST_LOCATION.sub("", " ".join(str(exc).split()))
    message = _JSON5_MESSAGE.search(text)
    return message.group(1) if message else text


def _insert(config: zenoh.Config, key: str, value, flag: str) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise ValueError(f"{flag} {' '.join(value)}: {zenoh_reason(exc)}") from None


# The link protocols zenoh 1.10 knows; those with a HOST:PORT address are checked further.
PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "unixpipe", "serial", "vsock")
_HOST_PORT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
_TLS_FILES = ("root_ca_certificate", "listen_certificate", "listen_private_key", "connect_certificate",
              "connect_private_key")


def check_endpoint(endpoint: str, flag: str, listen: bool = False) -> str:
    """``endpoint`` if it is one zenoh can use (PROTO/ADDRESS, a known protocol, a port 0-65535 for
    the IP protocols; 0 only to listen on); else ValueError naming it. zenoh itself accepts any
    such string and then retries it for ever, silently."""
    address = str(endpoint).split("?", 1)[0].split("#", 1)[0]
    proto, sep, where = address.partition("/")
    if not sep or not where:
        raise ValueError(f"{flag} {endpoint}: not an endpoint (PROTO/ADDRESS, e.g. tcp/127.0.0.1:7447)")
    if proto not in PROTOCOLS:
        raise ValueError(f"{flag} {endpoint}: unknown protocol {proto!r} (one of {', '.join(PROTOCOLS)})")
    if proto in _HOST_PORT_PROTOCOLS:
        host, colon, port = where.rpartition(":")
        if not colon or not host or not port.isdigit() or not (0 if listen else 1) <= int(port) <= 65535:
            raise ValueError(f"{flag} {endpoint}: the address must be HOST:PORT with a port {0 if listen else 1}-65535")
    return endpoint


def key_expression(text: str, flag: str | None = None) -> zenoh.KeyExpr:
    """``text`` as a zenoh key expression; ValueError with zenoh's reason (and ``flag``) if it is none."""
    try:
        return zenoh.KeyExpr(text)
    except zenoh.ZError as exc:
        what = f"{flag} {text!r}" if flag else repr(text)
        raise ValueError(f"{what} is not a key expression: {zenoh_reason(exc)}") from None


def endpoints_of(config: zenoh.Config, which: str, mode: str) -> list[str]:
    """The endpoints a config lists under ``which`` ('connect' or 'listen') for ``mode``."""
    value = json.loads(config.get_json(f"{which}/endpoints"))
    if isinstance(value, dict):
        value = value.get(mode) or []
    return [str(v) for v in value or []]


def _check_tls_files(config: zenoh.Config, mode: str, where: str) -> None:
    """Every certificate and key file a TLS (or QUIC) config names must exist: zenoh would retry a
    link it cannot set up for ever, without a word."""
    endpoints = endpoints_of(config, "connect", mode) + endpoints_of(config, "listen", mode)
    if not any(e.startswith(("tls/", "quic/")) for e in endpoints):
        return
    for name in _TLS_FILES:
        path = json.loads(config.get_json(f"transport/link/tls/{name}"))
        if isinstance(path, str) and not Path(path).is_file():
            raise ValueError(f"{where}: transport/link/tls/{name} {path}: no such file")


def zenoh_config(
    *,
    mode: str = "client",
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    zenoh_config_file: str | os.PathLike | None = None,
) -> zenoh.Config:
    """A zenoh.Config: the file (if given) first, then mode, endpoints and scouting from the flags.

    Endpoints from the flags replace those of the file only when given; multicast scouting is turned
    off unless the file sets it explicitly; a client or peer waits for its router (connect timeout
    -1) unless the file says otherwise.
    """
    if mode not in ("client", "peer", "router"):
        raise ValueError(f"mode must be 'client', 'peer' or 'router', got {mode!r}")
    file_scouting = None
    if zenoh_config_file is not None:
        path = Path(zenoh_config_file)
        if not path.is_file():
            raise ValueError(f"--zenoh-config {path}: no such file")
        try:
            config = zenoh.Config.from_file(str(path))
        except zenoh.ZError as exc:
            raise ValueError(f"--zenoh-config {path}: {zenoh_reason(exc)}") from None
        file_scouting = json.loads(config.get_json("scouting/multicast/enabled"))
    else:
        config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    if connect:
        _insert(config, "connect/endpoints", [check_endpoint(e, "--connect") for e in connect], "--connect")
    if listen:
        _insert(config, "listen/endpoints", [check_endpoint(e, "--listen", listen=True) for e in listen], "--listen")
    where = f"--zenoh-config {zenoh_config_file}" if zenoh_config_file is not None else "--connect/--listen"
    for which in ("connect", "listen"):
        for endpoint in endpoints_of(config, which, mode):
            check_endpoint(endpoint, f"--{which}" if zenoh_config_file is None else f"{where}: {which} endpoint",
                           listen=which == "listen")
    _check_tls_files(config, mode, where)
    if mode != "router" and json.loads(config.get_json("connect/timeout_ms")) is None:
        # Wait for the router instead of failing: nodes may start before it (compose, systemd), and
        # zenoh clients then also reconnect by themselves when it restarts.
        config.insert_json5("connect/timeout_ms", "-1")
    if file_scouting is None:
        config.insert_json5("scouting/multicast/enabled", "false")
    return config
