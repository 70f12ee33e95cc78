"""``hil train``, ``hil export``, ``hil eval``: learning the policy and judging it."""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil.cli_types import (
    finite_float,
    fraction,
    nonneg_float,
    nonneg_int,
    positive_float,
    positive_int,
    unit_fraction,
)
from hil.commands import CommandError, require_extra
from sim.config import ConfigError
from sim.description import BUILTIN_DESCRIPTIONS, DescriptionError
from sim.perturbation import PERTURBATION_NAMES
from sim.throw_families import FAMILIES
from sim.train import DEMO_TEACHERS, TrainConfig

TRAIN_FLAG_TYPES: dict[str, Callable[[str], Any]] = {
    **dict.fromkeys(("steps", "n_envs", "nthread", "torch_threads", "rollout_torch_threads",
                     "n_steps", "batch_size", "n_epochs", "checkpoint_every"), positive_int),
    **dict.fromkeys(("learning_rate", "clip_range", "max_grad_norm"), positive_float),
    **dict.fromkeys(("ent_coef", "vf_coef"), nonneg_float),
    "gamma": unit_fraction, "gae_lambda": fraction,
}
"""The validator of each ``TrainConfig`` flag; any other is >= 0 (int) or finite (float)."""
_DEFAULT_TYPES: dict[type, Callable[[str], Any]] = {int: nonneg_int, float: finite_float}


def register(subparsers: Any) -> None:
    """Add train, export and eval."""
    p = subparsers.add_parser("train", help="train the dodge policy with PPO",
                              description="Train with PPO on the batched twin. Every "
                              "hyperparameter of the YAML config can be overridden here.")
    p.add_argument("--description", default="rig", help="rig, human or a description YAML")
    p.add_argument("--config", help="training YAML (default: sim/configs/train_<description>.yaml)")
    p.add_argument("--seed", type=nonneg_int, default=0)
    p.add_argument("--out", type=Path, default=None,
                   help="run folder (default: runs/<description>)")
    p.add_argument("--resume", type=Path, help="run or checkpoint folder to continue from")
    for field in dataclasses.fields(TrainConfig):
        flag = "--" + field.name.replace("_", "-")
        if field.name == "randomization":
            continue  # ranges per name: the YAML config only
        if field.name == "net_arch":
            p.add_argument(flag, type=positive_int, nargs="+", default=None,
                           help="hidden layer sizes")
        elif field.type in ("bool", bool):
            p.add_argument(flag, type=_bool, default=None, metavar="true|false")
        elif field.name == "demo_teacher":
            p.add_argument(flag, choices=DEMO_TEACHERS, default=None)
        else:
            kind = float if field.type in ("float", float) else int
            p.add_argument(flag, type=TRAIN_FLAG_TYPES.get(field.name, _DEFAULT_TYPES[kind]),
                           default=None)
    p.set_defaults(func=_train)
    register_export_eval(subparsers)


def _bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


TRAIN_MODULES = ("stable_baselines3", "torch", "tensorboard")
EXPORT_MODULES = ("stable_baselines3", "torch", "onnx", "onnxscript")
REPORT_MODULES = ("matplotlib",)


def _train(args: argparse.Namespace) -> int:
    require_extra("hil train", *TRAIN_MODULES)
    from sim.train import train

    try:
        config = TrainConfig.load(args.config or _description_name(args.description))
        overrides = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig)
                     if getattr(args, f.name, None) is not None}
        config = config.replace(overrides, "command line")
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    out = args.out or Path("runs") / _description_name(args.description)
    if args.resume is not None and not (args.resume / "model.zip").exists():
        raise CommandError(f"--resume {args.resume}: no model.zip there; give a run folder "
                           "or one of its checkpoints/step_N folders")
    command = "hil " + shlex.join(sys.argv[1:]) if sys.argv[0].endswith("hil") else ""
    try:
        summary = train(args.description, config, args.seed, out, args.resume, command)
    except DescriptionError as exc:
        raise CommandError(str(exc)) from None
    state = "interrupted, checkpoint saved" if summary["interrupted"] else "done"
    print(f"{state}: {summary['steps']:,} steps in {summary['wall_time_s']:.0f} s "
          f"({summary['steps_per_s']:,.0f} steps/s), dodge rate over the last 1,000 "
          f"episodes {summary['dodge_rate_last_1000']:.1%}, falls "
          f"{summary['fall_rate_last_1000']:.1%}\npolicy: {out / 'model.zip'}; export it with "
          f"`hil export --run {out}`")
    return 130 if summary["interrupted"] else 0


def _description_name(description: str) -> str:
    return description if description in BUILTIN_DESCRIPTIONS else Path(description).stem


def register_export_eval(subparsers: Any) -> None:
    """Add export and eval (called by ``register``)."""
    p = subparsers.add_parser("export", help="export a trained run to an ONNX policy",
                              description="Bake the normalisation, the action clip and the "
                              "joint-target mapping into an ONNX file with metadata, check "
                              "it against the SB3 policy, and only then write it.")
    p.add_argument("--run", type=Path, required=True,
                   help="run folder (model.zip, vecnormalize.pkl), or one of its "
                   "checkpoints/step_N folders")
    p.add_argument("--out", type=Path,
                   help="ONNX file (default: RUN/<description>.onnx, in the run folder)")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.add_argument("--description",
                   help="rig, human or a description YAML (default: the one the run trained "
                   "on, from its summary.json)")
    p.set_defaults(func=_export)

    p = subparsers.add_parser("eval", help="evaluate policies on throws",
                              description="Run throws through the twin and measure each one. "
                              "Without a throw set, the paper's 17 scenarios are used.")
    p.add_argument("--policy", action="append", required=True,
                   help="ONNX file, 'still', 'reflex' or 'planner'; repeat to compare side "
                   "by side")
    p.add_argument("--description", default="rig")
    p.add_argument("--scenarios", choices=["paper17"], help="the paper's 17 test throws")
    p.add_argument("--throws", type=Path, help="CSV of throws (x,y,z,vx,vy,vz,radius)")
    p.add_argument("--random", type=positive_int, metavar="N", help="N random throws")
    p.add_argument("--near-misses", type=positive_int, metavar="N",
                   help="N near misses of the training sampler (a development set for "
                   "needless motion; the held-out one is --family near)")
    p.add_argument("--family", action="append", choices=FAMILIES, default=[],
                   help="a held-out throw family (docs/throws.md): aim, grid, toss or near; "
                   "repeat for several")
    p.add_argument("--n", type=positive_int, default=300, metavar="N",
                   help="throws per family (default 300)")
    p.add_argument("--seed", type=nonneg_int, default=1000,
                   help="seed of the random throws and the families")
    p.add_argument("--perturb", action="append", type=_perturbation_spec, default=[],
                   metavar="NAME=VALUE",
                   help="run every throw under this change (repeatable): "
                   + ", ".join(PERTURBATION_NAMES) + " (sim/perturbation.py)")
    p.add_argument("--robustness", action="store_true",
                   help="also run the whole robustness matrix on the same throws; with "
                   "--report, writes robustness.md, .json and .png there")
    p.add_argument("--json", type=Path, help="write the summary and per-throw records here")
    p.add_argument("--report", type=Path, help="write a Markdown report with plots here")
    p.add_argument("--nthread", type=positive_int, default=2, help="MuJoCo threads")
    p.set_defaults(func=_eval)


def _perturbation_spec(text: str) -> str:
    from sim.perturbation import parse_perturbations

    try:
        parse_perturbations([text])
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _export(args: argparse.Namespace) -> int:
    require_extra("hil export", *EXPORT_MODULES)
    from sim.description import load_description
    from sim.export import ParityError, export_verified, run_description

    if not (args.run / "model.zip").exists():
        raise CommandError(f"--run {args.run}: no model.zip there; train one with `hil train`")
    trained_on = run_description(args.run)
    name = args.description or trained_on
    if name is None:
        raise CommandError(f"--run {args.run}: no summary.json says which description it "
                           "trained on; pass --description rig|human|FILE.yaml")
    try:
        desc = load_description(name)
    except DescriptionError as exc:
        hint = "" if args.description else (f" (run {args.run} trained on it, says its "
                                            "summary.json); pass --description FILE.yaml")
        raise CommandError(f"{exc}{hint}") from None
    if args.description is not None and trained_on is not None:
        try:
            other = load_description(trained_on).name != desc.name
        except DescriptionError:
            other = False  # a YAML not found from here: --description says where it is
        if other:
            raise CommandError(f"--description {args.description}: the run trained on "
                               f"{trained_on!r} (its summary.json); drop --description")
    out = args.out or args.run / f"{desc.name}.onnx"
    if out.is_dir():
        raise CommandError(f"--out {out} is a folder; give the ONNX file to write, e.g. "
                           f"{out / (desc.name + '.onnx')}")
    if out.exists() and not args.force:
        raise CommandError(f"{out} exists; pass --force to replace it, or --out another file")
    try:
        worst = export_verified(args.run, out, desc)
    except ParityError as exc:
        raise CommandError(str(exc)) from None
    except OSError as exc:
        raise CommandError(f"--out {out}: cannot write: {exc.strerror or exc}") from None
    print(f"wrote {out} (description {desc.name!r}); largest difference from the SB3 policy "
          f"over 4,096 observations: {worst:.2e}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    import json

    if args.report:
        require_extra("hil eval --report", *REPORT_MODULES)
    if args.json is not None and args.json.is_dir():
        raise CommandError(f"--json {args.json} is a folder; give the JSON file to write")
    if args.report is not None and args.report.exists() and not args.report.is_dir():
        raise CommandError(f"--report {args.report} is a file; give the folder to write into")
    from sim.evaluation_run import EvalRequest, evaluate
    from sim.perturbation import parse_perturbations
    from sim.report import RenderingError

    if args.perturb and args.robustness:
        raise CommandError("--perturb and --robustness: give one (the matrix changes one "
                           "thing at a time from clean)")
    try:
        perturbation = parse_perturbations(args.perturb)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    chosen = args.throws or args.random or args.near_misses or args.family
    request = EvalRequest(description=args.description, policies=tuple(args.policy),
                          scenarios=args.scenarios == "paper17" or not chosen,
                          throws_file=args.throws, random=args.random or 0,
                          near_misses=args.near_misses or 0, seed=args.seed,
                          report=args.report, nthread=args.nthread,
                          families=tuple(args.family), family_n=args.n,
                          perturbation=perturbation, robustness=args.robustness)
    try:
        outcome = evaluate(request)
    except (DescriptionError, ConfigError, FileNotFoundError, ValueError,
            RenderingError) as exc:
        raise CommandError(str(exc)) from None
    print(outcome.table)
    if args.json:
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(outcome.json, indent=1) + "\n")
        except OSError as exc:
            raise CommandError(f"--json {args.json}: cannot write: {exc.strerror or exc}; "
                               "the table above has the results") from None
        print(f"wrote {args.json}")
    if args.report:
        print(f"wrote the report to {args.report / 'summary.md'}"
              + (f" and the robustness matrix to {args.report / 'robustness.md'}"
                 if args.robustness else ""))
    return 0
