"""Replay: the recorded keys and payloads go back onto real Zenoh, in order, paced by the recorded
times, filtered by key expression, looped; a bad file is one clear line."""

from __future__ import annotations

import threading
import time

import pytest

from schemas import keys
from services.nodes.replay import KeyFilter, ReplayConfig, main as replay_main
from services.nodes.session import open_session
from services.settings.zenoh import zenoh_config
from tests.test_record import accel_payload, alarm_payload, free_port
from schemas.recording import channel_spec_for
from services.recording.writer import RecordingWriter

SPACING_NS = 20_000_000  # 20 ms between recorded messages


@pytest.fixture(scope="module")
def router():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(zenoh_config(mode="router", listen=[endpoint])):
        yield endpoint


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """30 messages on two gearboxes and three kinds, 20 ms apart in log time."""
    path = tmp_path_factory.mktemp("replay") / "r.mcap"
    writer = RecordingWriter(path)
    sent = []
    for k in range(30):
        key, payload = [
            (keys.accel("gb1"), accel_payload(k)),
            (keys.alarm("gb1"), alarm_payload(k)),
            (keys.accel("gb2"), accel_payload(k)),
        ][k % 3]
        writer.write(channel_spec_for(key), payload, log_time=10**18 + k * SPACING_NS, publish_time=k)
        sent.append((key, payload))
    writer.close()
    return path, sent


def wait_routed(router: str, key: str, timeout: float = 20.0) -> None:
    """Until the router knows a subscriber on ``key``: another client's publisher matches it."""
    with open_session(zenoh_config(connect=[router])) as probe:
        publisher = probe.declare_publisher(key)
        deadline = time.monotonic() + timeout
        while not publisher.matching_status.matching:
            assert time.monotonic() < deadline, f"no subscriber on {key} reached the router"
            time.sleep(0.02)
        publisher.undeclare()


def replay_into_subscriber(router, path, **settings) -> tuple[list[tuple[str, bytes, str]], dict, float]:
    received: list[tuple[str, bytes, str]] = []
    with open_session(zenoh_config(connect=[router])) as session:
        sub = session.declare_subscriber(
            "gearmon/**", lambda s: received.append((str(s.key_expr), s.payload.to_bytes(), str(s.encoding)))
        )
        wait_routed(router, "gearmon/gb1/accel")
        started = time.monotonic()
        counters = replay_main(ReplayConfig(file=path, connect=[router], linger=0.3, **settings))
        elapsed = time.monotonic() - started
        sub.undeclare()
    return received, counters, elapsed


def test_replay_republishes_keys_and_payloads_in_order(router, recording):
    path, sent = recording
    received, counters, _ = replay_into_subscriber(router, path, speed="max")
    assert [(k, p) for k, p, _ in received] == sent
    assert counters["published"] == len(sent) and counters["passes"] == 1
    encodings = {k.split("/")[-1]: e for k, _, e in received}
    assert encodings == {"accel": "application/octet-stream", "alarm": "application/json"}


def test_replay_is_paced_by_recorded_times(router, recording):
    path, sent = recording
    span = (len(sent) - 1) * SPACING_NS / 1e9  # 0.58 s recorded
    received, _, elapsed = replay_into_subscriber(router, path, speed=2.0)
    assert len(received) == len(sent)
    assert elapsed >= span / 2  # never ahead of the recorded schedule


def test_replay_filters_by_key_expression(router, recording):
    path, sent = recording
    received, counters, _ = replay_into_subscriber(router, path, speed="max", keys=["gearmon/gb1/**"])
    assert [(k, p) for k, p, _ in received] == [(k, p) for k, p in sent if k.startswith("gearmon/gb1/")]
    assert counters["skipped"] == sum(1 for k, _ in sent if k.startswith("gearmon/gb2/"))
    wanted = KeyFilter(["gearmon/*/accel"])
    assert wanted("gearmon/gb7/accel") and not wanted("gearmon/gb7/alarm")
    with pytest.raises(ValueError, match="--keys"):
        KeyFilter(["a//b"])


def test_loop_starts_again_until_stopped(router, recording):
    path, sent = recording
    stop = threading.Event()
    received = []
    with open_session(zenoh_config(connect=[router])) as session:
        sub = session.declare_subscriber("gearmon/**", lambda s: received.append(s.payload.to_bytes()))
        wait_routed(router, "gearmon/gb1/accel")
        thread = threading.Thread(
            target=replay_main, args=(ReplayConfig(file=path, connect=[router], speed="max", loop=True, linger=0.1), stop)
        )
        thread.start()
        deadline = time.monotonic() + 20
        while len(received) < 2 * len(sent) + 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        stop.set()
        thread.join(20)
        sub.undeclare()
    assert not thread.is_alive()
    assert received[: 2 * len(sent)] == [p for _, p in sent] * 2


def test_bad_file_is_one_clear_line(tmp_path, capsys):
    from services.cli import main

    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x00" * 100)
    assert main(["replay", str(bad), "--connect", f"tcp/127.0.0.1:{free_port()}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an MCAP file" in err
    assert main(["replay", str(tmp_path / "missing.mcap")]) == 2
    assert "cannot read" in capsys.readouterr().err
