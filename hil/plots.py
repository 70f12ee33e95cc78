"""Plots of one run log (``hil plot LOG --out DIR``): what the joints, the limiter, the
tracker and the clock did, tick by tick.

Five PNGs, each a function of a ``RunRecord`` (``hil.runlog.read_run``) and the rig
description the run used:

- ``joints_vs_limits.png``: each joint's measured angle (deg) inside its position limits;
- ``commanded_vs_measured.png``: each joint's policy target, the command the limiter let
  through and the measured angle (deg), with the ticks the limiter changed marked;
- ``tracker_vs_estimate.png``: the tracker's samples at their capture time and the sphere
  estimate the policy saw (x, y, z in the rig frame, m), the number of samples that
  arrived each tick, and each throw's outcome;
- ``tick_timing.png``: the interval between ticks against the period, and each tick's
  compute time (ms), overruns marked.
- ``balance.png``: the centre of mass's margin inside the support polygon (cm) against
  the balance guard's floor and the polygon's edge, the ticks the guard held the body
  marked, and each throw's outcome.

matplotlib (the ``train`` extra) draws them without a display: figures are rendered by
the Agg canvas, never through ``pyplot``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from hil.runlog import RunRecord
from sim.balance_guard import GUARD_MARGIN_M
from sim.description import Description

PLOT_FILES = ("joints_vs_limits.png", "commanded_vs_measured.png", "tracker_vs_estimate.png",
              "tick_timing.png", "balance.png")
LIMIT_COLOUR = "#c0392b"
MEASURED_COLOUR = "#1f4e79"
COMMAND_COLOUR = "#e67e22"
TARGET_COLOUR = "#95a5a6"


def _figure(rows: int, cols: int, height_in: float) -> tuple[Any, np.ndarray]:
    from matplotlib.figure import Figure

    figure = Figure(figsize=(max(9.0, 4.2 * cols), height_in * rows), layout="constrained")
    axes = np.asarray(figure.subplots(rows, cols, sharex=True, squeeze=False))
    return figure, axes


def _joint_grid(record: RunRecord) -> tuple[Any, list[Any]]:
    n = len(record.joint_names)
    cols = 3
    figure, axes = _figure(math.ceil(n / cols), cols, 2.2)
    flat = list(axes.ravel())
    for extra in flat[n:]:
        extra.set_visible(False)
    for axis in flat[n - cols:n]:
        axis.set_xlabel("time (s)")
    return figure, flat[:n]


def plot_joints_vs_limits(record: RunRecord, desc: Description, out: Path) -> Path:
    """Write each joint's measured angle against its limits to ``out``; return ``out``."""
    figure, axes = _joint_grid(record)
    for j, axis in enumerate(axes):
        axis.plot(record.t, np.degrees(record.q[:, j]), color=MEASURED_COLOUR, lw=1.2,
                  label="measured")
        for bound in (desc.lower[j], desc.upper[j]):
            axis.axhline(math.degrees(bound), color=LIMIT_COLOUR, ls="--", lw=1)
        axis.set_title(record.joint_names[j], fontsize=9)
        axis.set_ylabel("deg")
    axes[0].legend(["measured", "position limits"], fontsize=7, loc="upper right")
    figure.suptitle(f"Joints vs limits: {record.path.name}")
    figure.savefig(out, dpi=90)
    return out


def plot_commanded_vs_measured(record: RunRecord, out: Path) -> Path:
    """Write each joint's target, command and measured angle to ``out``; return ``out``."""
    figure, axes = _joint_grid(record)
    for j, axis in enumerate(axes):
        axis.plot(record.t, np.degrees(record.target[:, j]), color=TARGET_COLOUR, lw=1,
                  label="policy target")
        axis.plot(record.t, np.degrees(record.command[:, j]), color=COMMAND_COLOUR, lw=1.2,
                  label="command (after the limiter)")
        axis.plot(record.t, np.degrees(record.q[:, j]), color=MEASURED_COLOUR, lw=1,
                  label="measured")
        limited = record.limited[:, j]
        if limited.any():
            axis.plot(record.t[limited], np.degrees(record.command[limited, j]), "x",
                      color=LIMIT_COLOUR, ms=3, label="limiter changed it")
        axis.set_title(f"{record.joint_names[j]} (limited {int(limited.sum())} ticks)",
                       fontsize=9)
        axis.set_ylabel("deg")
    handles, labels = [], []
    for axis in axes:
        for handle, label in zip(*axis.get_legend_handles_labels(), strict=True):
            if label not in labels:
                handles.append(handle)
                labels.append(label)
    figure.legend(handles, labels, loc="outside lower center", ncols=len(labels), fontsize=8)
    figure.suptitle(f"Commanded vs measured: {record.path.name}")
    figure.savefig(out, dpi=90)
    return out


def _mark_outcomes(record: RunRecord, axes: list[Any]) -> None:
    """Draw each throw's outcome of ``record`` as a vertical line on ``axes``, labelled on
    the first."""
    for event in record.events:
        if event.get("name") != "outcome":
            continue
        hit = event.get("hit_part")
        for axis in axes:
            axis.axvline(event["t"], color=LIMIT_COLOUR if hit else "#27ae60", ls=":", lw=1)
        axes[0].annotate(f"HIT {hit}" if hit else "dodged", (event["t"], 1.0),
                         xycoords=("data", "axes fraction"), fontsize=7, ha="right",
                         va="top", rotation=90)


def plot_tracker_vs_estimate(record: RunRecord, out: Path) -> Path:
    """Write the tracker's samples, the sphere estimate, the samples per tick and the
    outcomes to ``out``; return ``out``.

    A sample is drawn at its capture time (arrival less the latency the estimator
    compensated), where the estimate of the same moment should lie on it.
    """
    figure, axes = _figure(4, 1, 1.8)
    arrived = record.samples > 0
    captured = record.tracker_t - record.tracker_latency_s
    for k, (axis, name) in enumerate(zip(axes[:3, 0], "xyz", strict=True)):
        axis.plot(record.t, record.sphere_p[:, k], color=MEASURED_COLOUR, lw=1.2,
                  label="estimate")
        axis.plot(captured, record.tracker_p[:, k], ".", color=COMMAND_COLOUR, ms=3,
                  label="tracker sample")
        axis.set_ylabel(f"{name} (m)")
    axes[0, 0].legend(fontsize=7, loc="upper left")
    samples_axis = axes[3, 0]
    samples_axis.vlines(record.t[arrived], 0, record.samples[arrived], color=COMMAND_COLOUR,
                        lw=1)
    samples_axis.set_ylabel("tracker samples")
    samples_axis.set_xlabel("time (s)")
    _mark_outcomes(record, list(axes[:, 0]))
    estimated = int(np.isfinite(record.sphere_p[:, 0]).sum())
    figure.suptitle(f"Tracker vs estimate: {record.path.name} ({int(record.samples.sum())} "
                    f"samples, an estimate in {estimated} of {len(record.t)} ticks)")
    figure.savefig(out, dpi=90)
    return out


def plot_tick_timing(record: RunRecord, out: Path) -> Path:
    """Write the tick intervals and compute times (ms) to ``out``; return ``out``."""
    figure, axes = _figure(2, 1, 2.4)
    interval, compute = axes[0, 0], axes[1, 0]
    period_ms = record.period_s * 1000
    interval.plot(record.t[1:], np.diff(record.t) * 1000, color=MEASURED_COLOUR, lw=1)
    interval.axhline(period_ms, color=LIMIT_COLOUR, ls="--", lw=1,
                     label=f"period {period_ms:g} ms")
    interval.set_ylabel("tick interval (ms)")
    interval.legend(fontsize=8, loc="upper right")
    compute_ms = record.compute_s * 1000
    compute.plot(record.t, compute_ms, color=COMMAND_COLOUR, lw=1)
    p99 = float(np.percentile(compute_ms, 99))
    compute.axhline(p99, color=TARGET_COLOUR, ls="--", lw=1, label=f"p99 {p99:.3f} ms")
    if record.overrun.any():
        compute.plot(record.t[record.overrun], compute_ms[record.overrun], "o",
                     color=LIMIT_COLOUR, ms=3, label="overrun")
    compute.set_ylabel("compute (ms)")
    compute.set_xlabel("time (s)")
    compute.legend(fontsize=8, loc="upper right")
    clock = "real time" if record.header.get("realtime", True) else "virtual clock"
    figure.suptitle(f"Tick timing: {record.path.name} ({clock}, {int(record.overrun.sum())} "
                    "overruns)")
    figure.savefig(out, dpi=90)
    return out


def plot_balance(record: RunRecord, out: Path) -> Path:
    """Write the centre of mass's margin (cm), the guard's floor, the polygon's edge, the
    guarded ticks and the outcomes to ``out``; return ``out``."""
    figure, axes = _figure(1, 1, 3.0)
    axis = axes[0, 0]
    margin_cm = record.com_margin * 100
    axis.plot(record.t, margin_cm, color=MEASURED_COLOUR, lw=1.2, label="margin")
    axis.axhline(GUARD_MARGIN_M * 100, color=TARGET_COLOUR, ls="--", lw=1,
                 label="the balance guard's floor")
    axis.axhline(0.0, color=LIMIT_COLOUR, ls="--", lw=1, label="the polygon's edge (a fall)")
    if record.guarded.any():
        axis.plot(record.t[record.guarded], margin_cm[record.guarded], "o",
                  color=COMMAND_COLOUR, ms=3, label="guard held the body")
    axis.set_ylabel("centre of mass inside the feet (cm)")
    axis.set_xlabel("time (s)")
    axis.legend(fontsize=7, loc="lower left")
    _mark_outcomes(record, [axis])
    off = int((record.com_margin < 0).sum())
    figure.suptitle(f"Balance: {record.path.name} ({int(record.guarded.sum())} ticks guarded, "
                    f"{off} outside the polygon)")
    figure.savefig(out, dpi=90)
    return out


def plot_run(record: RunRecord, desc: Description, out_dir: Path) -> list[Path]:
    """Write the five plots of ``record`` into ``out_dir``; return their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    joints, commands, tracker, timing, balance = (out_dir / name for name in PLOT_FILES)
    return [plot_joints_vs_limits(record, desc, joints),
            plot_commanded_vs_measured(record, commands),
            plot_tracker_vs_estimate(record, tracker), plot_tick_timing(record, timing),
            plot_balance(record, balance)]
