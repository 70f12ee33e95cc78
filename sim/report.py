"""The evaluation report: a Markdown summary, PNG plots and a contact sheet of poses.

``write_report`` makes, in one folder:

- ``summary.md``: each policy's summary side by side, the paper scenarios' outcomes, the
  motion variety;
- ``outcomes_paper17.png``: outcome and clearance per paper scenario, per policy;
- ``clearance.png``, ``effort.png``: distributions over all throws, per policy;
- ``trajectories_paper17.png``: the crouch, waist and neck angles over time, per scenario;
- ``contact_sheet.png``: for each paper scenario, the pose at launch and at the sphere's
  closest approach (as the paper's Figure 3), rendered offscreen by MuJoCo.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from sim.actions import ACTION_NAMES
from sim.dodge import DodgeTask
from sim.evaluate import ThrowResult
from sim.throws import Scenario
from sim.twin import Twin

OUTCOME_COLOURS = {"dodged": "#2e7d32", "hit": "#c62828", "fell": "#6a1b9a", "timeout": "#9e9e9e"}
FRAME_SIZE = (240, 200)  # width, height of one contact-sheet frame, px


class RenderingError(RuntimeError):
    """MuJoCo cannot render offscreen here; the message says how to make it."""


class FrameGrabber:
    """Renders the pose of chosen simulations at launch and at closest approach."""

    def __init__(self, twin: Twin, simulations: set[int]) -> None:
        try:  # fail before any throw runs, not after minutes of evaluation
            mujoco.Renderer(twin.model, FRAME_SIZE[1], FRAME_SIZE[0]).close()
        except mujoco.FatalError as exc:
            backend = os.environ.get("MUJOCO_GL", "glfw (unset)")
            raise RenderingError(
                f"the report's contact sheet cannot be rendered with MUJOCO_GL={backend} "
                f"({exc}); run with MUJOCO_GL=egl (Mesa's EGL) or MUJOCO_GL=osmesa (apt-get "
                "install libosmesa6), or leave out --report") from None
        self.twin = twin
        self.simulations = simulations
        self.frames: dict[tuple[int, str], np.ndarray] = {}
        self._renderer: mujoco.Renderer | None = None
        self._model: mujoco.MjModel | None = None

    def __call__(self, task: DodgeTask, sim: int, moment: str) -> None:
        if sim not in self.simulations:
            return
        if self._renderer is None:
            self._model = task.batch.get_model(sim)
            self._renderer = mujoco.Renderer(self._model, FRAME_SIZE[1], FRAME_SIZE[0])
        model = task.batch.get_model(sim, self._model)
        data = task.batch.get_data(sim)
        mujoco.mj_forward(model, data)
        self._renderer.update_scene(data, camera="front_left")
        self.frames[(sim, moment)] = self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_report(folder: Path, twin: Twin, summaries: dict[str, dict[str, Any]],
                 results: dict[str, list[ThrowResult]],
                 scenario_results: dict[str, list[ThrowResult]],
                 scenarios: tuple[Scenario, ...], frames: dict[tuple[int, str], np.ndarray],
                 variety: dict[str, dict[str, Any]]) -> list[Path]:
    """Write the report files into ``folder``; return their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    if scenario_results:
        written.append(_plot_scenarios(folder, scenario_results, scenarios))
        first = next(iter(scenario_results.values()))
        written.append(_plot_trajectories(folder, twin, first, scenarios))
    if results:
        written.append(_plot_distribution(folder, results, "clearance_m", "clearance (m)",
                                          "clearance.png"))
        written.append(_plot_distribution(folder, results, "effort_rad",
                                          "effort: total joint travel (rad)", "effort.png"))
    if frames and scenarios:
        written.append(_contact_sheet(folder, frames, scenarios, scenario_results))
    written.append(_markdown(folder, summaries, scenario_results, scenarios, variety, written))
    return written


def _plot_scenarios(folder: Path, scenario_results: dict[str, list[ThrowResult]],
                    scenarios: tuple[Scenario, ...]) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(12, 4))
    width = 0.8 / len(scenario_results)
    for k, (name, res) in enumerate(scenario_results.items()):
        x = np.arange(len(res)) + k * width
        clearance = [max(r.clearance_m, -0.1) for r in res]
        ax.bar(x, clearance, width, color=[OUTCOME_COLOURS[r.outcome] for r in res],
               edgecolor="black", linewidth=0.4, label=name)
        for xi in x:
            ax.text(xi, 0.002, str(k + 1), ha="center", va="bottom", fontsize=7)
    ax.axhline(0, color="black", linewidth=0.8)
    ax.set_xticks(np.arange(len(scenarios)) + 0.4 - width / 2)
    ax.set_xticklabels([f"{s.id} {s.part.replace('_', ' ')}\nfrom {s.side}" for s in scenarios],
                       fontsize=7, rotation=35, ha="right")
    ax.set_ylabel("clearance (m); bar colour: outcome")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in OUTCOME_COLOURS.values()]
    ax.legend(handles, list(OUTCOME_COLOURS), loc="upper right", fontsize=8)
    key = ", ".join(f"{k + 1}: {name}" for k, name in enumerate(scenario_results))
    ax.set_title(f"Paper scenarios: outcome and closest gap (bar label: policy, {key})")
    fig.tight_layout()
    path = folder / "outcomes_paper17.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_distribution(folder: Path, results: dict[str, list[ThrowResult]], field: str,
                       label: str, filename: str) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for name, res in results.items():
        ax.hist([getattr(r, field) for r in res], bins=30, alpha=0.6, label=name)
    ax.set_xlabel(label)
    ax.set_ylabel("throws")
    ax.legend()
    fig.tight_layout()
    path = folder / filename
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_trajectories(folder: Path, twin: Twin, res: list[ThrowResult],
                       scenarios: tuple[Scenario, ...]) -> Path:
    plt = _pyplot()
    cols = 6
    rows = int(np.ceil(len(res) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 2.2 * rows), sharey=True)
    dt = twin.desc.control_period
    index = twin.actions.upper_index
    for ax, r, s in zip(axes.flat, res, scenarios, strict=False):
        t = np.arange(len(r.trajectory)) * dt
        ax.plot(t, twin.actions.crouch_amount(r.trajectory), label="crouch (0..1)")
        for name, i in zip(ACTION_NAMES[1:], index, strict=True):
            ax.plot(t, r.trajectory[:, i], label=f"{name} (rad)", linewidth=0.9)
        ax.set_title(f"{s.id}: {s.part} from {s.side} — {r.outcome}", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(res):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6, loc="upper left")
    fig.supxlabel("time since episode start (s)")
    fig.tight_layout()
    path = folder / "trajectories_paper17.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _contact_sheet(folder: Path, frames: dict[tuple[int, str], np.ndarray],
                   scenarios: tuple[Scenario, ...],
                   scenario_results: dict[str, list[ThrowResult]]) -> Path:
    plt = _pyplot()
    cols = 4  # two scenarios per row, each as (launch, closest)
    rows = int(np.ceil(len(scenarios) / 2))
    fig, axes = plt.subplots(rows, cols, figsize=(2.4 * cols, 2.1 * rows))
    outcomes = next(iter(scenario_results.values())) if scenario_results else []
    for ax in axes.flat:
        ax.axis("off")
    for k, s in enumerate(scenarios):
        for j, moment in enumerate(("launch", "closest")):
            ax = axes.flat[2 * k + j]
            if (k, moment) in frames:
                ax.imshow(frames[(k, moment)])
            label = "before" if moment == "launch" else (
                outcomes[k].outcome if k < len(outcomes) else "after")
            ax.set_title(f"{s.id} {s.part} ({s.side}): {label}", fontsize=7)
    fig.tight_layout()
    path = folder / "contact_sheet.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _markdown(folder: Path, summaries: dict[str, dict[str, Any]],
              scenario_results: dict[str, list[ThrowResult]], scenarios: tuple[Scenario, ...],
              variety: dict[str, dict[str, Any]], images: list[Path]) -> Path:
    lines = ["# Evaluation report", ""]
    for title, table in summaries.items():
        names = list(table)
        lines += [f"## {title}", "", "| metric | " + " | ".join(names) + " |",
                  "|---|" + "---|" * len(names)]
        keys = list(next(iter(table.values())))
        for key in keys:
            cells = [_cell(table[name].get(key)) for name in names]
            lines.append(f"| {key} | " + " | ".join(cells) + " |")
        lines.append("")
    if scenario_results:
        names = list(scenario_results)
        lines += ["## Paper scenarios", "", "| # | part | side | " + " | ".join(names) + " |",
                  "|---|---|---|" + "---|" * len(names)]
        for k, s in enumerate(scenarios):
            cells = []
            for name in names:
                r = scenario_results[name][k]
                part = f" {r.hit_part}" if r.hit_part else ""
                cells.append(f"{r.outcome}{part} ({r.clearance_m:+.3f} m)")
            lines.append(f"| {s.id} | {s.part} | {s.side} | " + " | ".join(cells) + " |")
        lines.append("")
    if variety:
        lines += ["## Motion variety", "",
                  "Mean pairwise RMS difference of joint trajectories over near-identical "
                  "throws (start moved ~2 cm, speed changed ~2%); 0 means identical copies.",
                  "", "| policy | throws x copies | variety (rad) |", "|---|---|---|"]
        for name, v in variety.items():
            lines.append(f"| {name} | {v['throws']} x {v['copies']} | "
                         f"{v['mean_pairwise_rms_rad']:.4f} |")
        lines.append("")
    lines += [f"![{p.stem}]({p.name})" for p in images if p.suffix == ".png"]
    path = folder / "summary.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, dict):
        return ", ".join(f"{k}: {v}" for k, v in value.items()) or "-"
    if value is None:
        return "-"
    return str(value)
