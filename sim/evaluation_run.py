"""One ``hil eval`` run: which throws, which policies, and what is printed and written.

``evaluate(EvalRequest)`` runs every policy on every requested throw set (the paper's 17
scenarios, a throw file, N random throws of the training sampler, N throws of each
held-out family of ``sim.throw_families``), summarises each (with the dodge rate per
target part, the upper body, side and flight-time bin), and returns the printable
side-by-side tables (one per set, and one over all throws when there are several sets)
and the JSON document (overall ``dodge_rate`` of the first policy, its summary, and per
set the summary and one record per throw; the other policies under ``compared``). With
``report`` it also measures the motion variety and writes ``sim.report``'s folder. Every
throw runs under the request's ``perturbation``; with ``robustness``, all of them again
under each row of ``sim.perturbation.ROBUSTNESS_MATRIX`` (``robustness``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sim.config import DodgeConfig, load_config
from sim.description import load_description
from sim.evaluate import (
    GROUP_KINDS,
    METRIC_LABELS,
    NEUTRAL_TOLERANCE_RAD,
    ThrowResult,
    motion_variety,
    run_throws,
    scenario_throws,
    summarize,
    wilson_interval,
)
from sim.perturbation import ROBUSTNESS_MATRIX, Perturbation
from sim.policy import Policy, load_policy
from sim.throw_families import Body, family_throws, twin_body
from sim.throws import Scenario, Throw, ThrowSampler, load_scenarios, read_throws
from sim.twin import Twin

if TYPE_CHECKING:
    from sim.report import Frame, FrameGrabber

VARIETY_SCENARIOS = 5
VARIETY_COPIES = 6


@dataclass(frozen=True)
class EvalRequest:
    """What to evaluate: policies (files or baseline names) and throw sets."""

    description: str
    policies: tuple[str, ...]
    scenarios: bool = True
    throws_file: Path | None = None
    random: int = 0
    near_misses: int = 0
    """Near misses of the training sampler (throws that would miss the still body), drawn
    with ``seed``: a development set for needless motion, apart from the held-out ``near``
    family."""
    seed: int = 1000
    report: Path | None = None
    nthread: int = 2
    families: tuple[str, ...] = ()
    """Held-out throw families (``sim.throw_families.FAMILIES``), ``family_n`` throws each,
    drawn with ``seed``."""
    family_n: int = 300
    perturbation: Perturbation = field(default_factory=Perturbation)
    """Every throw runs under this change of the twin and of what the policy sees."""
    robustness: bool = False
    """Also run every row of ``sim.perturbation.ROBUSTNESS_MATRIX`` on the same throws."""


@dataclass
class EvalOutcome:
    """The printable table and the JSON document of an evaluation."""

    table: str
    json: dict[str, Any] = field(default_factory=dict)


def throw_sets(request: EvalRequest, sampler: ThrowSampler, scenarios: tuple[Scenario, ...],
               body: Body | None = None) -> dict[str, list[Throw]]:
    """Return the request's throw sets by name (``paper17``, the file's name,
    ``random<N>_seed<S>``, ``nearmiss<N>_seed<S>``, ``<family><N>_seed<S>``), as the JSON
    document names them.

    The families are drawn against the still ``body`` (``sim.throw_families.twin_body``).
    """
    if request.families and body is None:
        raise ValueError("throw families need the still body to check their throws against")
    sets: dict[str, list[Throw]] = {}
    if request.scenarios:
        sets["paper17"] = scenario_throws(scenarios, sampler)
    if request.throws_file is not None:
        sets[request.throws_file.name] = read_throws(request.throws_file)
    # The random throws all hit the still body (a dodge rate over near misses would count
    # standing still as dodging); the near misses are the sampler's others.
    for name, count, near_miss_fraction in (("random", request.random, 0.0),
                                            ("nearmiss", request.near_misses, 1.0)):
        if count:
            only = ThrowSampler(dataclasses.replace(sampler.config,
                                                    near_miss_fraction=near_miss_fraction),
                                sampler.shapes, sampler.still_pose)
            sets[f"{name}{count}_seed{request.seed}"] = only.sample_many(
                np.random.default_rng(request.seed), count)
    for family in dict.fromkeys(request.families):
        assert body is not None
        sets[f"{family}{request.family_n}_seed{request.seed}"] = family_throws(
            family, request.family_n, request.seed, body)
    return sets


def evaluate(request: EvalRequest) -> EvalOutcome:
    """Run the evaluation ``request`` describes."""
    from tqdm import tqdm

    desc = load_description(request.description)
    twin = Twin(desc)
    config = load_config(desc.name)
    still = twin.still_pose
    sampler = ThrowSampler(config.throws, twin.shapes, (still.part_centers, still.part_rotations))
    scenarios = load_scenarios()
    sets = throw_sets(request, sampler, scenarios,
                      twin_body(twin, config.episode.pass_clearance_m))
    policies = [load_policy(p, desc) for p in request.policies]
    names = [p.name for p in policies]
    results: dict[str, dict[str, list[ThrowResult]]] = {n: {} for n in names}
    frames: dict[int, list[Frame]] = {}
    grabber: FrameGrabber | None = None
    total = sum(len(t) for t in sets.values()) * len(policies)
    with tqdm(total=total, unit="throw", desc="eval", disable=None) as bar:
        for k, policy in enumerate(policies):
            for set_name, throws in sets.items():
                hook = None
                if request.report is not None and k == 0 and set_name == "paper17":
                    from sim.report import FrameGrabber

                    grabber = FrameGrabber(twin, set(range(len(throws))))
                    hook = grabber
                results[policy.name][set_name] = run_throws(
                    twin, config, policy, throws, request.nthread, hook, bar.update,
                    request.perturbation)
    if grabber is not None:
        frames = grabber.render(results[names[0]]["paper17"])
    matrix: dict[str, dict[str, Any]] = {}
    if request.robustness:
        matrix = robustness(twin, config, policies, sets, request.nthread,
                            {n: [r for s in sets for r in results[n][s]] for n in names})

    summaries = {set_name: {n: summarize(results[n][set_name], twin) for n in names}
                 for set_name in sets}
    overall = {n: summarize([r for s in sets for r in results[n][s]], twin) for n in names}
    table = _table(overall, summaries)
    if request.perturbation.changes:
        table = f"under {request.perturbation.label}\n{table}"
    if matrix:
        table += "\n\n" + robustness_table(matrix, names)

    variety: dict[str, dict[str, Any]] = {}
    if request.report is not None:
        from sim.report import write_report

        first = scenario_throws(scenarios[:VARIETY_SCENARIOS], sampler)
        for policy in policies:
            variety[policy.name] = motion_variety(twin, config, policy, first, VARIETY_COPIES,
                                                  np.random.default_rng(request.seed),
                                                  request.nthread, request.perturbation)
        titled = {"all throws": overall, **summaries} if len(sets) > 1 else summaries
        write_report(request.report, twin, titled,
                     {n: [r for s in sets for r in results[n][s]] for n in names},
                     {n: results[n]["paper17"] for n in names} if "paper17" in sets else {},
                     scenarios if "paper17" in sets else (), frames, variety)
        if matrix:
            from sim.report import write_robustness

            write_robustness(request.report, matrix, names, robustness_table(matrix, names,
                                                                             markdown=True))

    def document(name: str) -> dict[str, Any]:
        return {"policy": name, "dodge_rate": overall[name]["dodge_rate"],
                "summary": overall[name],
                "sets": {s: {"summary": summaries[s][name],
                             "throws": [r.record() for r in results[name][s]]} for s in sets},
                "motion_variety": variety.get(name)}

    doc = {"description": desc.name, "perturbation": request.perturbation.changes,
           **document(names[0]), "compared": {n: document(n) for n in names[1:]}}
    if matrix:
        doc["robustness"] = matrix
    return EvalOutcome(table, doc)


def robustness(twin: Twin, config: DodgeConfig, policies: list[Policy],
               sets: dict[str, list[Throw]], nthread: int,
               clean: dict[str, list[ThrowResult]]) -> dict[str, dict[str, Any]]:
    """Run every row of the robustness matrix on all of ``sets``' throws, per policy.

    ``clean``: each policy's results without a perturbation (the matrix's clean row; run
    again if the request had one). Returns per row label: ``changes`` (the row's fields)
    and per policy the row's figures (``row_figures``), with the dodge rate's change from
    the clean row in points.
    """
    from tqdm import tqdm

    throws = [t for ts in sets.values() for t in ts]
    out: dict[str, dict[str, Any]] = {}
    with tqdm(total=len(throws) * len(policies) * len(ROBUSTNESS_MATRIX), unit="throw",
              desc="robustness", disable=None) as bar:
        for label, perturbation in ROBUSTNESS_MATRIX:
            row: dict[str, Any] = {"changes": perturbation.changes}
            for policy in policies:
                if not perturbation.changes and policy.name in clean:
                    results = clean[policy.name]
                    bar.update(len(throws))
                else:
                    results = run_throws(twin, config, policy, throws, nthread,
                                         progress=bar.update, perturbation=perturbation)
                row[policy.name] = row_figures(results)
            out[label] = row
    base = next((row for row in out.values() if not row["changes"]), None)
    for row in out.values():
        for name in (p.name for p in policies):
            rate, clean_rate = row[name]["dodge_rate"], base and base[name]["dodge_rate"]
            row[name]["dodge_rate_change_points"] = (
                round(100 * (rate - clean_rate), 2)
                if rate is not None and clean_rate is not None else None)
    return out


def row_figures(results: list[ThrowResult]) -> dict[str, Any]:
    """Return one robustness row's figures: the dodge rate [95% interval] over the throws
    that would hit the still body, falls and their share, needless motion on near misses."""
    threats = [r for r in results if r.still_gap_m is None or r.still_gap_m <= 0]
    near = [r for r in results if r.still_gap_m is not None and r.still_gap_m > 0]
    dodged = sum(r.outcome == "dodged" for r in threats)
    lo, hi = wilson_interval(dodged, len(threats))
    falls = sum(r.outcome == "fell" for r in results)
    moved = sum(r.peak_excursion_rad > NEUTRAL_TOLERANCE_RAD for r in near)
    return {"throws": len(results), "dodge_rate": dodged / len(threats) if threats else None,
            "dodge_rate_ci95": [round(lo, 4), round(hi, 4)], "falls": falls,
            "fall_rate": round(falls / len(results), 4) if results else 0.0,
            "needless_motion_rate": round(moved / len(near), 4) if near else None}


def robustness_table(matrix: dict[str, dict[str, Any]], names: list[str],
                     markdown: bool = False) -> str:
    """Return the robustness matrix as text (or Markdown): per row and policy the dodge
    rate [95% interval], its change from clean in points, falls, needless motion."""
    def cell(f: dict[str, Any]) -> str:
        if f["dodge_rate"] is None:
            rate = "-"
        else:
            lo, hi = f["dodge_rate_ci95"]
            change = f["dodge_rate_change_points"]
            rate = (f"{f['dodge_rate']:.1%} [{lo:.0%}, {hi:.0%}]"
                    + (f" {change:+.1f}" if change is not None else ""))
        still = f["needless_motion_rate"]
        return rate + f", {f['falls']} falls" + (f", moved {still:.0%}" if still is not None
                                                 else "")

    if markdown:
        lines = ["| perturbation | " + " | ".join(names) + " |",
                 "|---|" + "---|" * len(names)]
        lines += [f"| {label} | " + " | ".join(cell(row[n]) for n in names) + " |"
                  for label, row in matrix.items()]
        return "\n".join(lines)
    width = 48
    lines = ["robustness: dodge rate [95%], change from clean (points), falls, needless motion"
             " on near misses", "".ljust(24) + "".join(f"{n[:width - 2]:>{width}}"
                                                        for n in names)]
    lines += [f"  {label}".ljust(24) + "".join(f"{cell(row[n]):>{width}}" for n in names)
              for label, row in matrix.items()]
    return "\n".join(lines)


_ROWS = ("dodge_rate", "dodge_rate_ci95", "hit_score", "balance_failures", "guarded_throws",
         "mean_effort_rad", "mean_peak_speed_fraction", "max_peak_speed_fraction",
         "over_speed_tick_fraction", "mean_return_time_s", "dodges_back_in_1s")
_NEAR_ROWS = ("near_misses", "needless_motion_rate", "needless_motion_ci95", "near_misses_hit")
_LABEL_WIDTH = 52
_CELL_WIDTH = 22


def _table(overall: dict[str, dict[str, Any]],
           per_set: dict[str, dict[str, dict[str, Any]]]) -> str:
    """Return the side-by-side text tables: one per set (with its groups), and one over
    all throws first when there are several sets."""
    tables = [(s, t, True) for s, t in per_set.items()]
    if len(per_set) > 1:
        tables.insert(0, ("all throws", overall, False))
    blocks = [_one_table(title, table, with_groups) for title, table, with_groups in tables]
    return "\n\n".join(blocks)


def _one_table(title: str, table: dict[str, dict[str, Any]], with_groups: bool) -> str:
    names = list(table)
    first = next(iter(table.values()))
    lines = [f"{title} ({first['throws']} throws)".ljust(_LABEL_WIDTH)
             + "".join(f"{x[:_CELL_WIDTH - 2]:>{_CELL_WIDTH}}" for x in names)]
    rows = [k for k in _ROWS if first["still_body_hits"]]
    rows += [k for k in _NEAR_ROWS if first["near_misses"]]
    for key in rows:
        cells = [_text_cell(table[name].get(key)) for name in names]
        lines.append(f"  {METRIC_LABELS[key]}".ljust(_LABEL_WIDTH)
                     + "".join(f"{c:>{_CELL_WIDTH}}" for c in cells))
    if with_groups:
        for kind in GROUP_KINDS:
            labels = list(dict.fromkeys(g for name in names for g in table[name]["groups"][kind]))
            if not labels:
                continue
            what = "needless motion" if not first["still_body_hits"] else "dodge rate"
            lines.append(f"  {what} by {kind}, [95% interval], throws")
            for label in labels:
                cells = [_group_cell(table[name]["groups"][kind].get(label)) for name in names]
                lines.append(f"    {label}".ljust(_LABEL_WIDTH)
                             + "".join(f"{c:>{_CELL_WIDTH}}" for c in cells))
    return "\n".join(lines)


def _text_cell(value: Any) -> str:
    if isinstance(value, list):
        return f"[{value[0]:.3f}, {value[1]:.3f}]"
    if isinstance(value, float):
        return f"{value:.3f}"
    return "-" if value is None else str(value)


def _group_cell(group: dict[str, Any] | None) -> str:
    """Return ``rate [lo, hi] n`` of a group's dodge (or needless-motion) rate."""
    if group is None:
        return "-"
    rate = group.get("dodge_rate", group.get("needless_motion_rate"))
    lo, hi = group["ci95"]
    return f"{rate:.2f} [{lo:.2f},{hi:.2f}] {group['throws']:>4}"
