"""Benchmark the fault reaction: from a servo fault until it is off, and the others at rest.

Runs ``hil run --backend dynamixel`` in process on the in-process emulator (the real SDK,
emulator time on the monotonic clock) with a test policy, injects one persistent fault on
servo 8 (waist_pitch) at ``--at`` s of emulator time, during the policy run, ``--repeats``
times per fault kind, and prints a Markdown line per kind with medians (and the worst) of:
when the backend isolated the faulty servo (the torque off sent to it alone), when its
torque was off (the emulator's register; a missing servo hears nothing, so never), when
every other servo's torque was off (after their rest ramp), the rest ramp's ticks, the
exit code; then the bus's measured latency and state-read timeouts (for the first reply,
for the rest), and the ``uptime`` load.

Usage: ``PYTHONPATH=. python tools/bench_fault_reaction.py [--at 3.0] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from hil.dynamixel.bus import STATE_LENGTH, STATUS_BYTES, SYNC_READ_BYTES
from hil.emulator.faults import Fault, FaultKind
from hil.runlog import read_log
from hil.runtime import RunOptions, run
from tests.policy_fixtures import write_linear_policy
from tests.runtime_fixtures import emulated_backend

SERVO_ID = 8
KINDS = (FaultKind.MISSING, FaultKind.DROP_REPLY, FaultKind.CORRUPT_CRC,
         FaultKind.HARDWARE_ERROR)


def _figure(values: list[float], scale: float, unit: str) -> str:
    """Return ``median (max N)`` of ``values`` s in ``unit`` (``never`` where one is nan)."""
    array = np.array(values) * scale
    if np.isnan(array).any():
        return "never"
    return f"{np.median(array):.0f} (max {array.max():.0f}) {unit}"


def main() -> None:
    """Run ``--repeats`` faulty runs per kind and print the lines."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--at", type=float, default=3.0, help="fault time, emulator s")
    parser.add_argument("--repeats", type=int, default=5, help="runs per fault kind")
    args = parser.parse_args()
    latency = timeout = rest = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        policy = write_linear_policy(Path(tmp) / "linear.onnx")
        print("| fault on servo 8 | isolated after | its torque off after | others' torque "
              "off after (rest ramp) | rest ramp ticks | exit |")
        print("| --- | --- | --- | --- | --- | --- |")
        for kind in KINDS:
            isolated, faulty_off, others_off, ramp, codes = [], [], [], [], set()
            for _ in range(args.repeats):
                backend, chain, _ = emulated_backend()
                count = 1 if kind is FaultKind.HARDWARE_ERROR else None
                chain.inject(Fault(kind, servo_id=SERVO_ID, at_s=args.at, count=count))
                isolate = backend.bus.isolate
                at: list[float] = []

                def recorded(servo_id: int, isolate=isolate, at=at, chain=chain) -> None:
                    at.append(time.monotonic() - chain.start_time)
                    isolate(servo_id)

                backend.bus.isolate = recorded  # type: ignore[method-assign]
                codes.add(run(RunOptions(backend="dynamixel", policy=str(policy),
                                         duration_s=args.at + 2,
                                         log=Path(tmp) / "run.log.jsonl"), backend).code)
                index = [s.id for s in chain.servos].index(SERVO_ID)
                others = np.arange(len(chain.servos)) != index
                changes = [(t, torque) for t, torque in zip(chain.torque_at, chain.torque,
                                                            strict=True) if t > args.at]
                off = [t for t, torque in changes if not torque[index]]
                rest = [t for t, torque in changes if not torque[others].any()]
                isolated.append(at[0] - args.at if at else np.nan)
                faulty_off.append(off[0] - args.at if off else np.nan)
                others_off.append(rest[0] - args.at if rest else np.nan)
                ramp.append(read_log(Path(tmp) / "run.log.jsonl")[-1]["exit"]["ramp_ticks"])
                latency = backend.bus.latency_ms
                n = len(chain.servos)
                timeout = backend.bus.reply_timeout_ms(SYNC_READ_BYTES + n,
                                                       (STATUS_BYTES + STATE_LENGTH) * n)
                rest = backend.bus.rest_timeout_ms((STATUS_BYTES + STATE_LENGTH) * n, n)
            print(f"| {kind.value} | {_figure(isolated, 1000, 'ms')} | "
                  f"{_figure(faulty_off, 1000, 'ms')} | {_figure(others_off, 1000, 'ms')} | "
                  f"{np.median(ramp):.0f} | {', '.join(map(str, sorted(codes)))} |")
    print(f"bus: measured latency {latency:.2f} ms, state read timeout {timeout:.1f} ms for "
          f"the first reply (the SDK's own: 34 ms + bytes), {rest:.1f} ms for the rest")
    load = os.getloadavg()
    print(f"load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    main()
