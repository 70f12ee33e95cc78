"""The dodge task's settings: throw ranges, reward weights, episode timing (typed, frozen).

Defaults per description live in ``sim/configs/env_<description>.yaml``; unknown keys and
wrong types fail at load with the file and the field named.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from sim.balance_guard import GUARD_LOOKAHEAD_S
from sim.resources import shipped
from sim.rewards import RewardConfig
from sim.throws import NamedThrowConfig, ThrowConfig
from sim.yamlfile import ConfigError, build_dataclass, load_yaml

CONFIG_DIR = shipped("sim", "configs")


@dataclass(frozen=True)
class EpisodeConfig:
    """Episode timing (s, m): see ``sim/configs/env_rig.yaml`` for each field's meaning."""

    launch_delay_s: tuple[float, float] = (0.0, 0.2)
    settle_s: float = 0.3
    time_limit_s: float = 2.5
    pass_clearance_m: float = 0.25
    guard_lookahead_s: float = GUARD_LOOKAHEAD_S

    def __post_init__(self) -> None:
        low, high = self.launch_delay_s
        if not low <= high:
            raise ValueError(f"launch_delay_s: need min <= max, got [{low}, {high}]")
        if not self.guard_lookahead_s >= 0:
            raise ValueError(f"guard_lookahead_s: need >= 0 s, got {self.guard_lookahead_s}")


@dataclass(frozen=True)
class DodgeConfig:
    """Everything the dodge task needs besides the rig description."""

    throws: ThrowConfig
    rewards: RewardConfig
    episode: EpisodeConfig


def _pair(value: Any, where: str) -> tuple[float, float]:
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, int | float) for v in value)):
        raise ConfigError(f"{where}: expected [min, max], got {value!r}")
    lo, hi = float(value[0]), float(value[1])
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ConfigError(f"{where}: need finite min <= max, got [{lo}, {hi}]")
    return lo, hi


_THROW_PAIRS = ("distance_m", "azimuth_deg", "height_m", "flight_time_s", "speed_m_s",
                "radius_m")


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _named(raw: Any, where: str) -> NamedThrowConfig:
    if not isinstance(raw, dict) or set(raw) != {"distance_m", "speed_m_s", "radius_m"}:
        raise ConfigError(f"{where}: expected a mapping with distance_m, speed_m_s, radius_m")
    named = NamedThrowConfig(_pair(raw["distance_m"], f"{where}.distance_m"),
                             _number(raw["speed_m_s"], f"{where}.speed_m_s"),
                             _number(raw["radius_m"], f"{where}.radius_m"))
    if named.speed_m_s <= 0 or named.radius_m <= 0:
        raise ConfigError(f"{where}: speed_m_s and radius_m must be > 0")
    return named


def _throws(raw: Any, where: str) -> ThrowConfig:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected a mapping")
    optional = {"part_weights", "near_miss_fraction", "near_miss_m"}
    known = {*_THROW_PAIRS, "target_parts", "named", *optional}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown field; use one of "
                          f"{', '.join(sorted(known))}")
    missing = sorted(known - set(raw) - optional)
    if missing:
        raise ConfigError(f"{where}: missing field {missing[0]}")
    pairs = {name: _pair(raw[name], f"{where}.{name}") for name in _THROW_PAIRS}
    for name in ("distance_m", "flight_time_s", "speed_m_s", "radius_m"):
        if pairs[name][0] <= 0:
            raise ConfigError(f"{where}.{name}: values must be > 0")
    parts = raw["target_parts"]
    if not isinstance(parts, list) or not parts or not all(isinstance(p, str) for p in parts):
        raise ConfigError(f"{where}.target_parts: expected a list of body part names")
    weights = raw.get("part_weights", [1.0] * len(parts))
    if (not isinstance(weights, list) or len(weights) != len(parts)
            or not all(isinstance(w, int | float) and w >= 0 for w in weights)
            or sum(weights) <= 0):
        raise ConfigError(f"{where}.part_weights: expected one weight >= 0 per target part")
    near_miss = _number(raw.get("near_miss_fraction", 0.0), f"{where}.near_miss_fraction")
    if not 0 <= near_miss < 1:
        raise ConfigError(f"{where}.near_miss_fraction: expected a fraction in [0, 1)")
    return ThrowConfig(
        distance_m=pairs["distance_m"],
        azimuth_rad=(math.radians(pairs["azimuth_deg"][0]),
                     math.radians(pairs["azimuth_deg"][1])),
        height_m=pairs["height_m"], flight_time_s=pairs["flight_time_s"],
        speed_m_s=pairs["speed_m_s"], radius_m=pairs["radius_m"],
        target_parts=tuple(parts), named=_named(raw["named"], f"{where}.named"),
        part_weights=tuple(float(w) for w in weights), near_miss_fraction=near_miss,
        near_miss_m=_pair(raw.get("near_miss_m", [0.05, 0.3]), f"{where}.near_miss_m"),
    )


def load_config(path_or_description: str | Path = "rig") -> DodgeConfig:
    """Load a task config by description name (its shipped default) or path."""
    path = Path(path_or_description)
    if not path.suffix:
        path = CONFIG_DIR / f"env_{path_or_description}.yaml"
    try:
        raw = load_yaml(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read config: {exc}") from exc
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping with throws, rewards, episode")
    unknown = sorted(set(raw) - {"throws", "rewards", "episode"})
    if unknown:
        raise ConfigError(f"{path}: {unknown[0]}: unknown section; use throws, rewards, episode")
    return DodgeConfig(
        throws=_throws(raw.get("throws"), f"{path}: throws"),
        rewards=build_dataclass(RewardConfig, raw.get("rewards"), f"{path}: rewards"),
        episode=build_dataclass(EpisodeConfig, raw.get("episode"), f"{path}: episode"),
    )
