"""Looking at a run: the log read back as arrays, its plots, and the replay's posing."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from hil.cli import main
from hil.plots import PLOT_FILES
from hil.replay import ReplayScene
from hil.runlog import RunLogReadError, read_log, read_run
from sim.twin import Twin


@pytest.fixture(scope="module")
def run_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A log of the shipped policy dodging two throws on the twin (virtual clock)."""
    log = tmp_path_factory.mktemp("look") / "run.log.jsonl"
    assert main(["run", "--no-realtime", "--throw", "head:left", "--throw", "chest:front",
                 "--log", str(log)]) == 0
    return log


def test_the_log_reads_back_as_arrays_tick_by_tick(run_log: Path) -> None:
    record = read_run(run_log)
    n = len(record.t)
    assert n > 50 and record.q.shape == record.command.shape == (n, 12)
    assert record.limited.dtype == bool and record.sphere_p.shape == (n, 3)
    assert np.all(np.diff(record.t) > 0) and record.period_s == pytest.approx(0.02)
    seen = np.isfinite(record.sphere_p[:, 0])
    assert seen.any() and not seen.all()  # an estimate only while a sphere flies
    assert np.isnan(record.sphere_r[~seen]).all()
    assert [e["name"] for e in record.events].count("outcome") == 2
    assert record.summary is not None and record.summary["ticks"] == n
    # The centre of mass's margin as the policy saw it, and the balance guard's ticks.
    np.testing.assert_array_equal(record.com_margin, [r["obs"][10] for r in read_log(run_log)
                                                      if r.get("kind") == "tick"])
    assert record.com_margin.min() > 0
    assert record.guarded.dtype == bool
    assert record.guarded.sum() == record.summary["guarded_ticks"]


def test_the_log_holds_the_tracker_samples_and_the_estimate_lies_on_them(run_log: Path) -> None:
    record = read_run(run_log)
    m = int(record.samples.sum())
    assert m > 50 and record.tracker_t.shape == (m,) and record.tracker_p.shape == (m, 3)
    polled = np.repeat(np.arange(len(record.t)), record.samples)  # the tick of each sample
    assert np.all(record.tracker_t <= record.t[polled] + 1e-9)  # arrived by its tick
    assert np.all(np.diff(record.tracker_t) >= 0)
    # Where the policy saw an estimate on both sides of a sample's capture time, the
    # estimate there is the sample but for the tracker's noise (3 mm an axis).
    captured = record.tracker_t - record.tracker_latency_s
    after = np.searchsorted(record.t, captured)
    seen = np.isfinite(record.sphere_p[:, 0])
    both = (after > 0) & (after < len(record.t))
    both[both] &= seen[after[both] - 1] & seen[after[both]]
    before, after = after[both] - 1, after[both]
    w = ((captured[both] - record.t[before]) / (record.t[after] - record.t[before]))[:, None]
    estimate = (1 - w) * record.sphere_p[before] + w * record.sphere_p[after]
    error = np.linalg.norm(record.tracker_p[both] - estimate, axis=1)
    assert both.sum() > 50 and np.median(error) < 0.01 and error.max() < 0.03


def test_a_log_cut_off_by_a_kill_still_reads(run_log: Path, tmp_path: Path) -> None:
    lines = run_log.read_text().splitlines()
    cut = tmp_path / "cut.log.jsonl"
    cut.write_text("\n".join(lines[:40]) + "\n" + lines[40][:25])
    record = read_run(cut)
    assert record.summary is None and len(record.t) == 40 - 2  # header and the ramp event


def test_what_is_not_a_run_log_is_named(tmp_path: Path) -> None:
    throws = tmp_path / "throws.csv"
    throws.write_text("x,y,z,vx,vy,vz,radius\n")
    with pytest.raises(RunLogReadError, match=r"throws\.csv: not a run log"):
        read_run(throws)
    numbers = tmp_path / "numbers.jsonl"
    numbers.write_text("1\n2\n")
    with pytest.raises(RunLogReadError, match=r"numbers\.jsonl: not a run log \(a line is not"):
        read_run(numbers)
    header_only = tmp_path / "short.log.jsonl"
    header_only.write_text('{"kind": "header", "joint_names": ["a"], "rate_hz": 50}\n')
    with pytest.raises(RunLogReadError, match="has no ticks"):
        read_run(header_only)


def test_plot_writes_the_five_pngs(run_log: Path, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "plots"
    assert main(["plot", str(run_log), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(PLOT_FILES)
    for name in PLOT_FILES:
        data = (out / name).read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) > 20_000, name
    assert f"wrote 5 plots of {len(read_run(run_log).t)} ticks to {out}" in capsys.readouterr().out


def test_the_replay_poses_the_twin_as_the_log_says(run_log: Path, rig: Twin) -> None:
    record = read_run(run_log)
    scene = ReplayScene(record, rig)
    flying = int(np.flatnonzero(np.isfinite(record.sphere_p[:, 0]))[0])
    scene.show(flying)
    np.testing.assert_array_equal(scene.data.qpos[rig.joint_qpos], record.q[flying])
    np.testing.assert_array_equal(scene.data.qpos[rig.ball_qpos:rig.ball_qpos + 3],
                                  record.sphere_p[flying])
    limited = int(np.flatnonzero(record.limited.any(axis=1))[0])
    scene.show(limited)
    anchors = scene.limited_anchors(limited)
    assert anchors.shape == (int(record.limited[limited].sum()), 3)
    names = [n for n, hit in zip(record.joint_names, record.limited[limited], strict=True)
             if hit]
    assert f"limited: {', '.join(names)}" in scene.caption(limited)
    scene.show(0)
    np.testing.assert_array_equal(scene.data.qpos[rig.ball_qpos:rig.ball_qpos + 3],
                                  rig.parking)  # no estimate yet: the sphere parked


def test_replay_without_a_display_says_what_to_do(
        run_log: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["replay", str(run_log)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "DISPLAY is not set" in err
    assert f"`hil plot {run_log}`" in err


def test_plot_without_matplotlib_names_the_extra(
        run_log: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    assert main(["plot", str(run_log)]) == 2
    assert 'pip install "hil-dodge[train]"' in capsys.readouterr().err


def test_a_log_of_other_joints_is_refused_naming_the_fix(run_log: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    lines = run_log.read_text().splitlines()
    header = json.loads(lines[0])
    header["joint_names"] = [f"j{k}" for k in range(12)]
    other = tmp_path / "other.log.jsonl"
    other.write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n")
    assert main(["plot", str(other), "--out", str(tmp_path / "plots")]) == 2
    assert "are not those of description 'rig'; pass the description the run used" \
        in capsys.readouterr().err
    assert not (tmp_path / "plots").exists()
