"""Check: the rig policy dodges as often on the identified twin as on the rig it came from.

    python tools/check_identified_twin.py [--random 300] [--seed 7]
                                          [--overlay runs/identify/identify.yaml]
                                          [--out runs/check_identified_twin] [--json OUT.json]

The "true rig" is the twin with every servo made different as in ``tests/test_identify.py``
(kp x0.8, kv x1.6, a 10 ms actuation delay). Unless ``--overlay`` gives the result of an
earlier run, the script first identifies it: ``hil identify --backend sim --perturb
kp=0.8,kv=1.6,delay_ms=10 --free kp,kv,delay`` (emulated servos moved by that twin; about
2.5 minutes on 2 cores), writing its report to ``--out``. It then runs the shipped rig policy
on the same throws as ``hil eval --random N --seed S`` three times: on the true rig, on the
identified twin (the description with the fitted kp and kv of each joint, and the fitted
delay as ``servo_delay_ms``, both delays in whole 10 ms physics steps of the twin) and on
the nominal twin (for scale: what identification has to make up), and prints the three
dodge rates and how many throws end otherwise (dodged, hit, fell) than on the true rig.
A few seconds per 300 throws on 2 cores. Figures: docs/rig.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import yaml

from hil.cli import main as hil
from hil.identify import Perturbation as RigPerturbation
from sim.config import load_config
from sim.description import Description, load_description
from sim.evaluate import run_throws, summarize
from sim.evaluation_run import EvalRequest, throw_sets
from sim.identify import with_servo
from sim.perturbation import Perturbation
from sim.policy import load_policy
from sim.resources import shipped
from sim.throws import ThrowSampler
from sim.twin import Twin

TRUE_RIG = RigPerturbation(kp=0.8, kv=1.6, delay_s=0.010)
"""How the true rig's servos differ from the twin's (every joint)."""


def identified(desc: Description, overlay: Path) -> tuple[Description, float]:
    """Return the description with the overlay's fitted kp and kv per joint, and the
    fitted delay (s; the median over the joints: ``fit_all`` shares one)."""
    joints = yaml.safe_load(overlay.read_text())["joints"]
    missing = sorted(set(desc.joint_names) - set(joints))
    if missing:
        raise SystemExit(f"{overlay}: no fit of {', '.join(missing)}; identify every joint")
    values = {name: {"kp": float(v["kp"]), "kv": float(v["kv"])} for name, v in joints.items()}
    return (with_servo(desc, values),
            statistics.median(float(v["delay_s"]) for v in joints.values()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--random", type=int, default=300, metavar="N")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--overlay", type=Path,
                        help="identify.yaml of an earlier run (default: identify now)")
    parser.add_argument("--out", type=Path, default=Path("runs/check_identified_twin"),
                        help="where the identification writes its report")
    parser.add_argument("--policy", type=Path, default=shipped("hil", "policies", "rig.onnx"))
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument("--nthread", type=int, default=2)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python "
          f"{platform.python_version()}, load average {os.getloadavg()[0]:.2f}", flush=True)

    desc = load_description("rig")
    overlay = args.overlay
    started = time.perf_counter()
    if overlay is None:
        code = hil(["identify", "--backend", "sim", "--perturb",
                    f"kp={TRUE_RIG.kp:g},kv={TRUE_RIG.kv:g},delay_ms={TRUE_RIG.delay_s * 1e3:g}",
                    "--free", "kp,kv,delay", "--out", str(args.out)])
        if code:
            raise SystemExit(code)
        overlay = args.out / "identify.yaml"
        print(f"identified in {time.perf_counter() - started:.0f} s", flush=True)
    fitted, delay_s = identified(desc, overlay)

    config = load_config(desc.name)
    twin = Twin(desc)
    policy = load_policy(args.policy, desc)  # made for the nominal description
    request = EvalRequest(desc.name, (), scenarios=False, random=args.random, seed=args.seed)
    still = twin.still_pose
    sampler = ThrowSampler(config.throws, twin.shapes, (still.part_centers, still.part_rotations))
    (throws,) = throw_sets(request, sampler, ()).values()
    rigs = {"true rig": (TRUE_RIG.apply(desc), TRUE_RIG.delay_s),
            "identified twin": (fitted, delay_s), "nominal twin": (desc, 0.0)}
    figures: dict[str, dict[str, float]] = {}
    truth: list[str] = []
    for name, (rig_desc, delay) in rigs.items():
        started = time.perf_counter()
        results = run_throws(Twin(rig_desc), config, policy, throws, args.nthread,
                             perturbation=Perturbation(servo_delay_ms=delay * 1e3))
        rate = summarize(results, twin)["dodge_rate"]
        outcomes = [r.outcome for r in results]
        truth = truth or outcomes
        differ = sum(a != b for a, b in zip(outcomes, truth, strict=True))
        figures[name] = {"dodge_rate": rate, "servo_delay_ms": round(delay * 1e3, 3),
                         "outcomes_unlike_true_rig": differ}
        print(f"{name:16s} dodge rate {100 * rate:5.1f}%, {differ:3d} of {len(throws)} "
              f"throws end unlike on the true rig (delay {delay * 1e3:.2f} ms; "
              f"{time.perf_counter() - started:.0f} s)", flush=True)
    gap = 100 * (figures["identified twin"]["dodge_rate"] - figures["true rig"]["dodge_rate"])
    print(f"identified - true: {gap:+.1f} points (target: within 2)")
    if args.json:
        args.json.write_text(json.dumps({"throws": f"random{args.random}_seed{args.seed}",
                                         "overlay": str(overlay), "rigs": figures,
                                         "gap_points": round(gap, 2)}, indent=1) + "\n")


if __name__ == "__main__":
    main()
