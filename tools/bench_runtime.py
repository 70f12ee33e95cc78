"""Benchmark the runtime: inference, tick compute, sustained loop rate, reaction latency.

Prints a Markdown report:

- policy inference p50/p99 (one observation through onnxruntime, single thread);
- tick compute p50/p99 (everything in a tick but the bus wait: estimate, kinematics,
  observation, inference, rate and safety limits, referee, log line), from ``hil run``;
- sustained loop rate and overruns at 50 Hz and 200 Hz on the sim backend (real time) and
  on the dynamixel backend over ``hil emulate``'s pseudo-terminal (a separate process);
- reaction latency: from a tracker datagram's arrival to the first command that differs
  from the no-sphere command, on the sim backend with the UDP feed (the datagram that
  completes the estimator's minimum track; the first ones cannot change anything).

Usage: ``python tools/bench_runtime.py [--policy hil/policies/rig.onnx|planner] [--seconds 10]``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import platform
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from hil.backend import ExitBehaviour, JointState
from hil.estimator import SphereEstimate
from hil.policy_runner import Decision, PolicyRunner
from hil.runlog import read_log
from hil.runtime import DEFAULT_POLICY, RunOptions, prepare, run
from hil.tracker import UdpFeed, encode_datagram
from sim.description import load_description
from sim.observation import OBSERVATION_NAMES
from sim.policy import Policy, load_policy
from sim.twin import Twin

SPHERE_OBS = slice(OBSERVATION_NAMES.index("sphere_visible"), len(OBSERVATION_NAMES))
"""The observation entries that describe the sphere (all zero: no sphere)."""


def _ms(values: list[float] | np.ndarray, q: float) -> float:
    return float(np.percentile(np.asarray(values), q) * 1000)


def bench_inference(policy: Policy, twin: Twin, n: int = 5000) -> tuple[float, float]:
    """Return inference p50, p99 in ms over ``n`` single observations of a resting rig."""
    runner = PolicyRunner(policy, twin, 0.05)
    obs, _ = runner.observe(_resting_state(twin), None)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        runner.infer(obs)
        times.append(time.perf_counter() - t0)
    return _ms(times, 50), _ms(times, 99)


def _resting_state(twin: Twin) -> JointState:
    return JointState(np.zeros(twin.n_joints), np.zeros(twin.n_joints),
                      np.zeros(twin.n_joints, bool))


def run_hil(options: RunOptions) -> dict[str, Any]:
    """Run ``options`` as ``hil run`` does, in process; return the summary plus the
    sustained tick rate."""
    with contextlib.redirect_stdout(io.StringIO()):
        outcome = run(options)
    if outcome.code:
        print(f"  ({outcome.log_path.name}: exit {outcome.code}: {outcome.message})",
              file=sys.stderr)
    ticks = [r["t"] for r in read_log(outcome.log_path) if r["kind"] == "tick"]
    rate = (len(ticks) - 1) / (ticks[-1] - ticks[0]) if len(ticks) > 1 else float("nan")
    return {**outcome.summary, "rate": rate}


class _Emulator:
    """``hil emulate`` in a subprocess; ``path`` is its pseudo-terminal."""

    def __enter__(self) -> _Emulator:
        self.process = subprocess.Popen([sys.executable, "-m", "hil.cli", "emulate"],
                                        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                        text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        assert self.process.stdout is not None
        self.path = self.process.stdout.readline().strip()
        return self

    def __exit__(self, *exc: object) -> None:
        self.process.terminate()
        self.process.wait(timeout=10)


def bench_reaction(policy: str, rate_hz: float, trials: int) -> list[float]:
    """Return reaction latencies, s: the track-making datagram's arrival to the first command
    the sphere changed.

    ``hil run`` on the sim backend in real time with a UDP tracker (no latency
    compensation); a sender thread throws ``trials`` spheres at the rig as datagrams at
    100 Hz. The estimator needs ``min_samples`` of them before the policy sees a sphere,
    so the ``min_samples``-th datagram is the one the reaction can follow.
    """
    period = 1.0 / rate_hz
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()):
        prepared = prepare(RunOptions(
            policy=str(policy), tracker="udp://127.0.0.1:0", log=Path(tmp) / "r.log.jsonl",
            on_exit=ExitBehaviour.OFF, tracker_latency_s=0.0, rate_hz=rate_hz,
            duration_s=1.5 + trials * 0.8))
        assert isinstance(prepared.tracking.feed, UdpFeed)
        address = prepared.tracking.feed.address
        runner = prepared.runner
        min_samples = prepared.estimator.config.min_samples
        arrivals: list[float] = []  # when each trial's track-making datagram was sent, s
        reactions: list[float] = []  # when each trial's first changed command was written, s
        armed = threading.Event()

        def send() -> None:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
                time.sleep(1.0)
                rng = np.random.default_rng(0)
                for _ in range(trials):
                    time.sleep(float(rng.uniform(0.3, 0.3 + period)))  # random phase vs ticks
                    t0 = time.monotonic()
                    armed.set()
                    for k in range(12):
                        tau = k * 0.01
                        p = (1.5 - 5.0 * tau, 0.0, 1.0 + 0.5 * tau - 4.9 * tau * tau)
                        time.sleep(max(0.0, t0 + tau - time.monotonic()))
                        if k == min_samples - 1:
                            arrivals.append(time.monotonic())
                        sender.sendto(encode_datagram(time.monotonic(), p, 0.05), address)
                    time.sleep(0.3)  # the track goes stale: no sphere again
                    armed.clear()

        def on_tick(now: float, decision: Decision, estimate: SphereEstimate | None) -> None:
            # The first tick whose command the sphere changed: its targets differ from those
            # the same observation without the sphere gives (written just before this hook).
            if not armed.is_set() or estimate is None or len(reactions) >= len(arrivals):
                return
            blind = decision.obs.copy()
            blind[SPHERE_OBS] = 0.0
            if np.max(np.abs(runner.infer(blind)[1] - decision.targets)) > 1e-6:
                reactions.append(time.monotonic())

        threading.Thread(target=send, daemon=True).start()
        prepared.run(on_tick=on_tick)
    return [r - a for r, a in zip(reactions, arrivals, strict=False)]


def main() -> int:
    """Run the benchmarks and print the report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default=str(DEFAULT_POLICY),
                        help="ONNX file, 'still', 'reflex' or 'planner'")
    parser.add_argument("--seconds", type=float, default=10.0, help="per loop-rate run")
    parser.add_argument("--trials", type=int, default=30, help="reaction-latency throws")
    args = parser.parse_args()
    desc = load_description("rig")
    twin = Twin(desc)
    policy = load_policy(args.policy, desc)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}; policy {args.policy}")
    p50, p99 = bench_inference(policy, twin)
    print(f"\n| measure | p50 | p99 |\n| --- | --- | --- |\n"
          f"| policy inference | {p50:.3f} ms | {p99:.3f} ms |")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        def options(name: str, **fields: Any) -> RunOptions:
            return RunOptions(policy=str(args.policy), duration_s=args.seconds,
                              log=Path(tmp) / f"{name}.log.jsonl", **fields)

        fast = run_hil(options("fast", realtime=False))
        print(f"| tick compute, sim, no real time | {fast['compute_p50_ms']:.3f} ms | "
              f"{fast['compute_p99_ms']:.3f} ms |")
        for rate in (50, 200):
            s = run_hil(options(f"sim{rate}", rate_hz=rate))
            rows.append(("sim", rate, s))
        with _Emulator() as emulator:
            for rate in (50, 200):
                s = run_hil(options(f"dxl{rate}", backend="dynamixel", port=emulator.path,
                                    rate_hz=rate))
                rows.append(("dynamixel (pty emulator)", rate, s))
    print("\n| backend | rate | ticks | sustained | overruns | compute p50 / p99 | "
          "bus p50 / p99 |\n| --- | --- | --- | --- | --- | --- | --- |")
    for name, rate, s in rows:
        print(f"| {name} | {rate} Hz | {s['ticks']} | {s['rate']:.1f} Hz | {s['overruns']} | "
              f"{s['compute_p50_ms']:.3f} / {s['compute_p99_ms']:.3f} ms | "
              f"{s['bus_p50_ms']:.3f} / {s['bus_p99_ms']:.3f} ms |")
    print("\n| reaction latency (sim, UDP) | p50 | p99 | max | trials |\n"
          "| --- | --- | --- | --- | --- |")
    for rate in (50, 200):
        latency = bench_reaction(args.policy, rate, args.trials)
        print(f"| {rate} Hz | {_ms(latency, 50):.1f} ms | {_ms(latency, 99):.1f} ms | "
              f"{max(latency) * 1000:.1f} ms | {len(latency)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
