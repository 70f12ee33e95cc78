"""The runtime config of ``hil run``: one YAML (``hil/configs/run.yaml`` ships the defaults).

``RunConfig`` gathers the settings the runtime's parts already take as frozen
dataclasses (the description, the limiter, the exit, the estimator, the loop and the
simulated tracker) and the dynamixel backend's fault timeout, so a lab tunes its rig in a
file instead of the source.
``load_run_config`` reads one through ``sim.yamlfile.build_dataclass`` (unknown fields,
wrong types, keys written twice and each part's own checks name the file and the field)
and checks what spans parts: the description loads and the rest pose fits it.
``config_record`` is the JSON form the run log's header carries.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hil.backend import ExitConfig
from hil.backends.dynamixel import DEFAULT_FAULT_TIMEOUT_S
from hil.estimator import EstimatorConfig
from hil.loop import LoopConfig
from hil.safety import SafetyConfig
from hil.tracker import TrackerImperfections
from sim.description import BUILTIN_DESCRIPTIONS, Description, DescriptionError, load_description
from sim.resources import shipped
from sim.yamlfile import ConfigError, build_dataclass, load_yaml

DEFAULT_RUN_CONFIG = shipped("hil", "configs", "run.yaml")


@dataclass(frozen=True)
class DynamixelConfig:
    """Settings of the dynamixel backend a run takes (``hil.backends.dynamixel``).

    ``fault_timeout_s`` s: how long a bus error may persist, retried, before the run stops
    (exit 3). The bus itself (ports, servos, registers) is the firmware bus file's.
    """

    fault_timeout_s: float = DEFAULT_FAULT_TIMEOUT_S

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fault_timeout_s) and self.fault_timeout_s >= 0):
            raise ValueError(f"fault_timeout_s {self.fault_timeout_s}: give a time >= 0 s")


@dataclass(frozen=True)
class RunConfig:
    """Everything ``hil run`` is configured with (fields: ``hil/configs/run.yaml``)."""

    description: str = "rig"
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    exit: ExitConfig = field(default_factory=ExitConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    tracker: TrackerImperfections = field(default_factory=TrackerImperfections)
    dynamixel: DynamixelConfig = field(default_factory=DynamixelConfig)


def load_run_config(path: Path = DEFAULT_RUN_CONFIG) -> tuple[RunConfig, Description]:
    """Return the runtime config in ``path`` and the description it names.

    A description path is relative to the config file. Raises ConfigError naming the file
    and the field.
    """
    path = Path(path)
    try:
        raw = load_yaml(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the runtime config: {exc.strerror}") from None
    except yaml.YAMLError as exc:  # a key written twice too
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    config = build_dataclass(RunConfig, raw, f"{path}:")
    name = config.description
    try:
        desc = load_description(name if name in BUILTIN_DESCRIPTIONS or Path(name).is_absolute()
                                else path.parent / name)
    except DescriptionError as exc:
        raise ConfigError(f"{path}: description: {exc}") from None
    rest = config.exit.rest_pose
    if rest is not None:
        if len(rest) != len(desc.joints):
            raise ConfigError(f"{path}: exit.rest_pose: {len(rest)} angles for the "
                              f"{len(desc.joints)} joints of {desc.name!r} "
                              f"({', '.join(desc.joint_names)})")
        margin = config.safety.soft_margin
        outside = [n for n, q, lo, hi in zip(desc.joint_names, rest, desc.lower, desc.upper,
                                             strict=True) if not lo + margin <= q <= hi - margin]
        if outside:
            raise ConfigError(f"{path}: exit.rest_pose: outside the soft limits for "
                              f"{', '.join(outside)}; move it inside the joint range by "
                              f"safety.soft_margin ({margin:g} rad)")
    return config, desc


def config_record(config: RunConfig) -> dict[str, Any]:
    """Return ``config`` as plain JSON values (enums by value), for the run log's header."""

    def plain(value: Any) -> Any:
        if isinstance(value, enum.Enum):
            return value.value
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        if isinstance(value, list | tuple | np.ndarray):
            return [plain(v) for v in value]
        return value

    return {k: plain(v) for k, v in dataclasses.asdict(config).items()}


def with_overrides(config: Any, **values: Any) -> Any:
    """Return frozen dataclass ``config`` with the fields in ``values`` replaced, skipping
    the None ones (a flag not given); the dataclass's own checks run again."""
    changes = {k: v for k, v in values.items() if v is not None}
    return dataclasses.replace(config, **changes) if changes else config
