"""Export a trained policy to ONNX, with everything the runtime needs baked in.

The graph takes raw observations ``obs`` (batch, N_OBS) float32 and returns ``action``
(batch, 7) in [-1, 1] and ``joint_targets`` (batch, n_joints) rad: the VecNormalize
statistics (with their clip), the policy's deterministic action (for a policy of level
actions, ``sim.action_levels``, each action's most likely level), the clip to [-1, 1] and
the mapping to joint targets (``sim.actions``) are all inside, so the runtime needs only
onnxruntime and the file.

Metadata (``metadata_props``, all strings, lists as JSON): joint names, observation and
action names, control period, action scaling (crouch pose, joint limits), the rig
description's name and SHA-256, training steps, seed and the source commit.
``check_metadata`` compares them with a rig and names the first field that differs.

``export_verified`` is the whole export: it writes beside the target under a temporary
name, checks parity with the SB3 policy, and only then renames the file into place, so a
policy that fails the check leaves nothing behind. ``run_description`` says which
description a run trained on (its ``summary.json``), so that the metadata names the
description the policy learnt on, not a default.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from sim.action_levels import COUNTS, LEVELS, is_level_policy, level_values
from sim.actions import ACTION_NAMES, ActionMap
from sim.description import Description
from sim.observation import N_OBS, OBSERVATION_NAMES

FORMAT_VERSION = "1"
PARITY_TOLERANCE = 1e-5
"""Largest |ONNX action - SB3 action| an export may show (actions are in [-1, 1])."""


class PolicyMismatchError(ValueError):
    """A policy file does not fit the rig; the message names the field."""


class ParityError(ValueError):
    """An exported graph differs from the trained policy; nothing was written."""


def policy_metadata(desc: Description, steps: int, seed: int, commit: str) -> dict[str, str]:
    """Return the metadata a policy for ``desc`` carries."""
    actions = ActionMap.from_description(desc)
    return {
        "format_version": FORMAT_VERSION,
        "description": desc.name,
        "description_sha256": desc.sha256,
        "joint_names": json.dumps(list(desc.joint_names)),
        "observation_names": json.dumps(list(OBSERVATION_NAMES)),
        "action_names": json.dumps(list(ACTION_NAMES)),
        "control_period_s": repr(desc.control_period),
        "crouch_pose_rad": json.dumps(actions.crouch_pose.tolist()),
        "joint_lower_rad": json.dumps(actions.lower.tolist()),
        "joint_upper_rad": json.dumps(actions.upper.tolist()),
        "training_steps": str(steps),
        "seed": str(seed),
        "source_commit": commit,
    }


CHECKED_FIELDS = ("format_version", "joint_names", "observation_names", "action_names",
                  "control_period_s", "description_sha256")


def check_metadata(metadata: dict[str, str], desc: Description, source: str) -> None:
    """Raise PolicyMismatchError naming the first field where ``metadata`` and ``desc`` differ."""
    expected = policy_metadata(desc, 0, 0, "")
    for field in CHECKED_FIELDS:
        if field not in metadata:
            raise PolicyMismatchError(f"{source}: metadata has no '{field}'; re-export the "
                                      "policy with `hil export`")
        if metadata[field] != expected[field]:
            hint = ("the rig description changed since training (or the policy is for another "
                    "rig): retrain with `hil train`, or use the description it was trained on"
                    if field == "description_sha256" else "it was exported for another rig")
            raise PolicyMismatchError(
                f"{source}: policy field '{field}' is {metadata[field]!r} but the rig "
                f"'{desc.name}' has {expected[field]!r}; {hint}")


def _policy_module(model: Any, obs_mean: np.ndarray, obs_var: np.ndarray, clip_obs: float,
                   epsilon: float, actions: ActionMap) -> Any:
    """Return a torch module: raw observation -> (action, joint targets)."""
    import torch

    class ExportedPolicy(torch.nn.Module):
        mean: torch.Tensor
        std: torch.Tensor
        crouch: torch.Tensor
        upper: torch.Tensor
        lower: torch.Tensor
        place: torch.Tensor

        def __init__(self) -> None:
            super().__init__()
            policy = model.policy
            self.features = policy.mlp_extractor.policy_net
            self.action_net = policy.action_net
            f32 = torch.float32
            self.register_buffer("mean", torch.as_tensor(obs_mean, dtype=f32))
            self.register_buffer("std", torch.as_tensor(np.sqrt(obs_var + epsilon), dtype=f32))
            self.register_buffer("crouch", torch.as_tensor(actions.crouch_pose, dtype=f32))
            self.register_buffer("upper", torch.as_tensor(actions.upper[actions.upper_index],
                                                          dtype=f32))
            self.register_buffer("lower", torch.as_tensor(actions.lower[actions.upper_index],
                                                          dtype=f32))
            # (6, n_joints) one-hot rows place the waist and neck targets in joint order.
            place = np.zeros((len(actions.upper_index), actions.n_joints))
            place[np.arange(len(actions.upper_index)), actions.upper_index] = 1.0
            self.register_buffer("place", torch.as_tensor(place, dtype=f32))
            self.clip_obs = clip_obs
            self.levels = is_level_policy(model)
            self.level_values = [torch.tensor(values, dtype=f32) for values in LEVELS]

        def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            x = torch.clamp((obs - self.mean) / self.std, -self.clip_obs, self.clip_obs)
            out = self.action_net(self.features(x))
            if self.levels:  # each action's most likely level, as its value
                action = torch.stack([
                    values[block.argmax(dim=1)] for block, values in
                    zip(out.split(list(COUNTS), dim=1), self.level_values, strict=True)], dim=1)
            else:
                action = torch.clamp(out, -1.0, 1.0)
            crouch = torch.clamp(action[:, :1], 0.0, 1.0) * self.crouch
            up = action[:, 1:]
            upper = torch.where(up > 0, up * self.upper, -up * self.lower)
            return action, crouch + upper @ self.place

    return ExportedPolicy().eval()


def load_run(run: Path) -> tuple[Any, Any]:
    """Return the SB3 PPO model and the VecNormalize statistics of run folder ``run``."""
    import pickle

    from stable_baselines3 import PPO

    from sim.train import MODEL_FILE, NORMALIZE_FILE

    model = PPO.load(run / MODEL_FILE, device="cpu")
    with open(run / NORMALIZE_FILE, "rb") as f:
        norm = pickle.load(f)
    return model, norm


def export_policy(run: Path, out: Path, desc: Description, seed: int | None = None) -> Path:
    """Export run folder ``run`` (model.zip, vecnormalize.pkl) to ONNX file ``out``."""
    import onnx
    import torch

    from sim.train import SUMMARY_FILE, source_commit

    model, norm = load_run(run)
    summary = json.loads((run / SUMMARY_FILE).read_text()) if (run / SUMMARY_FILE).exists() else {}
    module = _policy_module(model, norm.obs_rms.mean, norm.obs_rms.var, norm.clip_obs,
                            norm.epsilon, ActionMap.from_description(desc))
    dummy = torch.zeros(1, N_OBS)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.onnx.export(module, (dummy,), str(out), input_names=["obs"],
                      output_names=["action", "joint_targets"],
                      dynamic_shapes={"obs": {0: torch.export.Dim("batch")}},
                      opset_version=18, dynamo=True)
    proto = onnx.load(str(out))  # with the exporter's weights file, if it wrote one
    meta = policy_metadata(desc, int(model.num_timesteps),
                           int(summary.get("seed", seed if seed is not None else -1)),
                           summary.get("source_commit", source_commit()))
    for key, value in meta.items():
        proto.metadata_props.add(key=key, value=value)
    onnx.save(proto, str(out), save_as_external_data=False)  # one self-contained file
    out.with_name(out.name + ".data").unlink(missing_ok=True)
    return out


def parity(run: Path, onnx_file: Path, desc: Description, n: int = 4096, seed: int = 0) -> float:
    """Return the largest |ONNX action - SB3 deterministic action| over ``n`` observations.

    The observations are drawn around the training distribution (the VecNormalize mean,
    three standard deviations wide), so the comparison covers what the policy sees.
    """
    from sim.policy import OnnxPolicy

    model, norm = load_run(run)
    rng = np.random.default_rng(seed)
    std = np.sqrt(norm.obs_rms.var)
    obs = (norm.obs_rms.mean + rng.uniform(-3, 3, (n, N_OBS)) * std).astype(np.float32)
    normalized = norm.normalize_obs(obs)
    expected, _ = model.predict(normalized, deterministic=True)
    actual = OnnxPolicy(onnx_file, desc)(obs)
    if is_level_policy(model):
        # A choice between two levels whose logits tie within float error may go either
        # way in another runtime: such observations are left out.
        clear = _clear_choices(model, normalized)
        expected, actual = level_values(expected)[clear], actual[clear]
    return float(np.abs(actual - np.clip(expected, -1.0, 1.0)).max())


LOGIT_TIE = 1e-4
"""Level logits closer than this are a tie that float error may break either way."""


def _clear_choices(model: Any, normalized: np.ndarray) -> np.ndarray:
    """Return (n,) bool: every action's best level leads its second by ``LOGIT_TIE``."""
    import torch

    policy = model.policy
    with torch.no_grad():
        logits = policy.action_net(policy.mlp_extractor.policy_net(
            torch.as_tensor(normalized, dtype=torch.float32))).numpy()
    clear = np.ones(len(logits), dtype=bool)
    for block in np.split(logits, np.cumsum(COUNTS)[:-1], axis=1):
        top = np.sort(block, axis=1)
        clear &= top[:, -1] - top[:, -2] > LOGIT_TIE
    return clear


def run_description(run: Path) -> str | None:
    """Return the description run folder ``run`` trained on (None: no summary says).

    A run's ``summary.json`` records it; a checkpoint (``RUN/checkpoints/step_N``) has
    none and takes its run's.
    """
    from sim.train import SUMMARY_FILE

    folders = [run]
    if run.parent.name == "checkpoints":
        folders.append(run.parent.parent)
    for folder in folders:
        if (folder / SUMMARY_FILE).exists():
            description = json.loads((folder / SUMMARY_FILE).read_text()).get("description")
            return str(description) if description is not None else None
    return None


def export_verified(run: Path, out: Path, desc: Description,
                    tolerance: float = PARITY_TOLERANCE) -> float:
    """Export ``run`` to ``out`` if it matches the SB3 policy; return the largest difference.

    The file is written beside ``out`` under a temporary name and renamed onto ``out``
    only once ``parity`` is within ``tolerance``; otherwise ParityError, and neither the
    temporary file nor ``out`` (an existing ``out`` stays as it was) is touched.
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    handle, name = tempfile.mkstemp(dir=out.parent, prefix=f".{out.stem}-", suffix=".onnx")
    os.close(handle)
    temporary = Path(name)
    try:
        export_policy(run, temporary, desc)
        worst = parity(run, temporary, desc)
        if worst > tolerance:
            raise ParityError(f"the exported graph differs from the trained policy by "
                              f"{worst:.2e} (> {tolerance:g}) over 4,096 observations; "
                              f"nothing written to {out}")
        os.replace(temporary, out)
    finally:
        temporary.unlink(missing_ok=True)
        temporary.with_name(temporary.name + ".data").unlink(missing_ok=True)
    return worst
