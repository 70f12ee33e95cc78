"""The authenticated tracker: signed datagrams, replays refused, loopback-only without a key."""

from __future__ import annotations

import importlib.util
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from hil.cli import main
from hil.tracker import (
    DropReason,
    UdpConfig,
    UdpFeed,
    encode_datagram,
    encode_signed,
    load_key,
)
from tests.policy_fixtures import linear_policy  # noqa: F401
from tests.runtime_fixtures import free_udp_port, run_hil

KEY = b"0123456789abcdef0123456789abcdef"


def _track_send() -> ModuleType:
    path = Path(__file__).resolve().parents[1] / "tools" / "track_send.py"
    spec = importlib.util.spec_from_file_location("track_send", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def feed() -> Iterator[UdpFeed]:
    udp = UdpFeed(UdpConfig(port=0, key=KEY))
    yield udp
    udp.close()


def _send(feed: UdpFeed, *datagrams: bytes) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        for data in datagrams:
            sender.sendto(data, feed.address)


def test_the_shipped_client_signs_as_the_feed_checks() -> None:
    sender = _track_send().SignedSender(KEY, ("127.0.0.1", 9))
    try:
        data = sender.datagram(12.5, (1.0, 0.5, 1.25), 0.04)
        assert data == encode_signed(KEY, sender.sequence, 12.5, (1.0, 0.5, 1.25), 0.04)
    finally:
        sender.close()


def test_signed_samples_pass_and_forgeries_replays_and_unsigned_ones_do_not(
        feed: UdpFeed) -> None:
    good = [encode_signed(KEY, 10 + k, 100.0 + 0.01 * k, (1.0, 0.0, 1.0)) for k in range(3)]
    forged = encode_signed(b"another key, 32 bytes long......", 99, 100.1, (0.3, 0.0, 1.0))
    tampered = bytearray(encode_signed(KEY, 50, 100.2, (1.0, 0.0, 1.0)))
    tampered[20] ^= 1  # x changed after signing
    _send(feed, *good, good[1], forged, bytes(tampered), encode_datagram(100.3, (1, 0, 1)),
          encode_datagram(100.4, (1, 0, 1), binary=True), good[2][:-1])
    assert len(feed.poll(5.0)) == 3
    assert feed.drops == {DropReason.REPLAYED: 1, DropReason.BAD_MAC: 2,
                          DropReason.UNSIGNED: 2, DropReason.MALFORMED: 1}


def test_a_replay_is_refused_even_when_it_arrives_before_newer_ones(feed: UdpFeed) -> None:
    first = encode_signed(KEY, 1, 1.0, (1.0, 0.0, 1.0))
    _send(feed, first, encode_signed(KEY, 2, 1.01, (1.0, 0.0, 1.0)), first)
    assert len(feed.poll(2.0)) == 2 and feed.drops == {DropReason.REPLAYED: 1}


def test_a_datagram_recorded_in_one_run_is_a_replay_in_the_next(tmp_path: Path) -> None:
    marks = tmp_path / "tracker.key.seq"
    recorded = encode_signed(KEY, 5, 1.0, (1.0, 0.0, 1.0))
    first = UdpFeed(UdpConfig(port=0, key=KEY, sequence_file=marks))
    try:
        _send(first, recorded, encode_signed(KEY, 6, 1.01, (1.0, 0.0, 1.0)))
        assert len(first.poll(2.0)) == 2
    finally:
        first.close()
    assert marks.stat().st_mode & 0o777 == 0o600
    for run in range(2):  # replayed at the start of each later run, before the tracker
        feed = UdpFeed(UdpConfig(port=0, key=KEY, sequence_file=marks))
        try:
            _send(feed, recorded, encode_signed(KEY, 7 + run, 2.0, (1.0, 0.0, 1.0)))
            assert len(feed.poll(3.0)) == 1 and feed.drops == {DropReason.REPLAYED: 1}
        finally:
            feed.close()
    # Without a kept mark, the same replay is taken: what the file is for.
    memoryless = UdpFeed(UdpConfig(port=0, key=KEY))
    try:
        _send(memoryless, recorded)
        assert len(memoryless.poll(2.0)) == 1
    finally:
        memoryless.close()


def test_without_a_key_signed_datagrams_are_not_taken_unchecked() -> None:
    udp = UdpFeed(UdpConfig(port=0))
    try:
        _send(udp, encode_signed(KEY, 1, 1.0, (1.0, 0.0, 1.0)))
        assert udp.poll(2.0) == [] and udp.drops == {DropReason.NO_KEY: 1}
    finally:
        udp.close()


@pytest.mark.parametrize("host", ["0.0.0.0", "192.0.2.1", "::"])
def test_listening_beyond_loopback_needs_a_key(host: str) -> None:
    with pytest.raises(ValueError, match="without --tracker-key: any host on the network"):
        UdpConfig(host=host, port=9870)
    UdpConfig(host=host, port=9870, key=KEY)  # with a key: allowed
    UdpConfig(host="::1", port=9870)  # loopback, IPv6 too


def test_hil_run_refuses_an_unkeyed_tracker_on_all_interfaces(tmp_path: Path, capsys) -> None:
    assert main(["run", "--policy", "still", "--tracker", "udp://0.0.0.0:9870",
                 "--log", str(tmp_path / "run.log.jsonl")]) == 2
    err = capsys.readouterr().err
    assert "--tracker-key FILE" in err and "udp://127.0.0.1:9870" in err


def test_a_key_file_others_can_read_or_too_short_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "tracker.key"
    _track_send().make_key(path)
    assert len(load_key(path)) == 64 and path.stat().st_mode & 0o777 == 0o600
    path.chmod(0o644)
    with pytest.raises(ValueError, match=f"chmod 600 {path}"):
        load_key(path)
    path.write_text("short\n")
    path.chmod(0o600)
    with pytest.raises(ValueError, match="5 bytes; give at least 16"):
        load_key(path)


def _flight(tau: float) -> tuple[float, float, float]:
    """Return the sphere centre (m) ``tau`` s into a throw from 2 m in front, at 5 m/s."""
    return (2.0 - 5.0 * tau, 0.1, 1.0 + 1.0 * tau - 4.905 * tau * tau)


def test_hil_run_follows_only_the_signed_tracker(tmp_path: Path, capsys,
                                                linear_policy: Path) -> None:  # noqa: F811
    key_file = tmp_path / "tracker.key"
    track_send = _track_send()
    track_send.make_key(key_file)
    port = free_udp_port()
    stop = threading.Event()

    def track() -> None:
        sender = track_send.SignedSender(track_send.read_key(key_file), ("127.0.0.1", port))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
            time.sleep(1.0)
            captured = []
            for k in range(40):  # the real tracker, 100 Hz; an attacker between its samples
                if stop.is_set():
                    break
                captured.append(sender.datagram(100.0 + k * 0.01, _flight(k * 0.01), 0.05))
                attacker.sendto(captured[-1], ("127.0.0.1", port))
                attacker.sendto(encode_datagram(100.0 + k * 0.01 + 0.005, (0.3, 0.0, 0.5)),
                                ("127.0.0.1", port))
                attacker.sendto(captured[k // 2], ("127.0.0.1", port))  # an old one again
                time.sleep(0.01)
        sender.close()

    thread = threading.Thread(target=track, daemon=True)
    thread.start()
    try:
        result = run_hil(["--policy", str(linear_policy), "--tracker",
                          f"udp://127.0.0.1:{port}", "--tracker-key", str(key_file),
                          "--duration", "2.5"], tmp_path / "run.log.jsonl", capsys)
    finally:
        stop.set()
        thread.join(timeout=5)
    assert result.code == 0, result.message
    tracker = result.summary["tracker"]
    assert tracker["accepted"] == 40
    assert tracker["drops"] == {"unsigned": 40, "replayed": 40}
    # The run kept its sequence high-water mark beside the key, for the next run.
    assert (tmp_path / "tracker.key.seq").stat().st_size == 8
    seen = [t for t in result.ticks if t["sphere"] is not None]
    velocities = np.array([t["sphere"]["v"] for t in seen[3:]])
    np.testing.assert_allclose(velocities[:, :2], [[-5.0, 0.0]] * len(velocities), atol=0.5)


def test_a_flood_is_drained_between_ticks_and_the_real_tracker_gets_through() -> None:
    # 10,000 datagrams/s for 0.3 s (unsigned, and replays of one signed datagram) around a
    # real tracker at 100 Hz: far more than a small socket buffer holds between two polls.
    feed = UdpFeed(UdpConfig(port=0, key=KEY, receive_buffer=32768))
    replay = encode_signed(KEY, 1, 0.99, (1.0, 0.0, 1.0))
    _send(feed, replay)
    real = 30

    def flood() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            for k in range(real):
                sender.sendto(encode_signed(KEY, 2 + k, 1.0 + 0.01 * k, (1.0, 0.0, 1.0)),
                              feed.address)
                for _burst in range(10):
                    for j in range(10):
                        sender.sendto(replay if j % 2 else b'{"t": 9, "p": [1, 0, 1]}',
                                      feed.address)
                    time.sleep(0.001)

    thread = threading.Thread(target=flood)
    thread.start()
    accepted = len(feed.poll(time.monotonic()))
    while thread.is_alive():
        feed.wait_until(time.monotonic() + 0.02)
        accepted += len(feed.poll(time.monotonic()))
    thread.join()
    feed.wait_until(time.monotonic() + 0.05)
    accepted += len(feed.poll(time.monotonic()))
    feed.close()
    assert accepted - 1 >= 0.95 * real, feed.drops
    assert feed.drops[DropReason.UNSIGNED] + feed.drops[DropReason.REPLAYED] + feed.drops[
        DropReason.OVERFLOW] == 100 * real
