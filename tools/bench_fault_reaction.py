"""Benchmark the fault reaction: from a servo fault until the healthy servos' torque is off.

Runs ``hil run --backend dynamixel`` in process on the in-process emulator (the real SDK,
emulator time on the monotonic clock) with a test policy, injects one persistent fault on
servo 8 (waist_pitch) at ``--at`` s of emulator time, during the policy run, and prints a
Markdown line per fault kind: the time until every other servo had torque off, the exit
code and the ``uptime`` load.

Usage: ``python tools/bench_fault_reaction.py [--at 3.0]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np

from hil.emulator.faults import Fault, FaultKind
from hil.runtime import RunOptions, run
from tests.policy_fixtures import write_linear_policy
from tests.runtime_fixtures import emulated_backend

SERVO_ID = 8
KINDS = (FaultKind.MISSING, FaultKind.DROP_REPLY, FaultKind.CORRUPT_CRC,
         FaultKind.HARDWARE_ERROR)


def main() -> None:
    """Run one faulty run per kind and print the lines."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--at", type=float, default=3.0, help="fault time, emulator s")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        policy = write_linear_policy(Path(tmp) / "linear.onnx")
        print("| fault on servo 8 | healthy servos torque off after | exit |")
        print("| --- | --- | --- |")
        for kind in KINDS:
            backend, chain, _ = emulated_backend()
            count = 1 if kind is FaultKind.HARDWARE_ERROR else None
            chain.inject(Fault(kind, servo_id=SERVO_ID, at_s=args.at, count=count))
            code = run(RunOptions(backend="dynamixel", policy=str(policy),
                                  duration_s=args.at + 2, log=Path(tmp) / "run.log.jsonl"),
                       backend).code
            others = np.array([s.id != SERVO_ID for s in chain.servos])
            off = [t for t, torque in zip(chain.torque_at, chain.torque, strict=True)
                   if t > args.at and not torque[others].any()]
            after = f"{1000 * (off[0] - args.at):.0f} ms" if off else "never"
            print(f"| {kind.value} | {after} | {code} |")
    load = os.getloadavg()
    print(f"load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    main()
