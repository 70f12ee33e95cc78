"""The per-user cache (``sim.cache``): an entry is found only under the key of what it was
computed from, and a bad or unwritable entry costs a recomputation, never a wrong array."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim import cache


@pytest.fixture(autouse=True)
def cache_in(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("HIL_DODGE_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_key_follows_every_input_and_the_code() -> None:
    import sim.actions
    import sim.geometry

    key = cache.cache_key("model", b"\x00\x01", modules=(sim.actions,))
    assert key == cache.cache_key("model", b"\x00\x01", modules=(sim.actions,))
    assert key != cache.cache_key("model", b"\x00\x02", modules=(sim.actions,))
    assert key != cache.cache_key("model", b"\x00\x01", modules=(sim.geometry,))
    # Inputs are length-prefixed: moving a byte from one input to the next is a new key.
    assert cache.cache_key("ab", "c") != cache.cache_key("a", "bc")


def test_stored_entry_comes_back_only_with_its_key_and_shape() -> None:
    array = np.array([[0.5, -np.inf], [1.0, 2.0]])
    cache.store("table", "k1", array)
    np.testing.assert_array_equal(cache.load("table", "k1", (2, 2)), array)
    assert cache.load("table", "k2", (2, 2)) is None
    assert cache.load("table", "k1", (2, 3)) is None
    assert not list(cache.cache_dir().glob("*.tmp"))


def test_unreadable_entry_is_recomputed(cache_in: Path) -> None:
    cache.store("table", "k1", np.zeros(3))
    cache.entry_path("table", "k1").write_bytes(b"not an array")
    assert cache.load("table", "k1", (3,)) is None
    cache.entry_path("table", "k1").write_bytes(b"")
    assert cache.load("table", "k1", (3,)) is None


def test_unwritable_cache_keeps_nothing_and_raises_nothing(cache_in: Path) -> None:
    cache_in.parent.mkdir(exist_ok=True)
    cache_in.write_text("a file where the directory should be")
    cache.store("table", "k1", np.zeros(3))
    assert cache.load("table", "k1", (3,)) is None
