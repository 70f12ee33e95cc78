"""The rig as it really is: changes of the twin's servos and of what the policy sees.

A ``Perturbation`` holds one set of changes fixed (``hil eval --perturb NAME=VALUE``, the
robustness matrix); a ``Randomization`` draws them per episode from ranges (training, so
that the policy meets the rig's spread before the rig). Both hand the dodge task the same
per-episode values (``draw``), which ``sim.dodge.DodgeTask`` applies in one place:

==================  ====  ==========================================================
name                unit  what changes
==================  ====  ==========================================================
latency_ms          ms    the sphere is seen this late (the joints are read fresh)
estimator_latency_ms
                    ms    the latency the runtime's estimator is told of and makes up
                          for (``hil run``'s ``estimator.latency_s``): the sphere seen
                          carried that far along its arc (0: seen late; no randomised
                          range: training and the robustness matrix leave it out)
tracker_hz          Hz    the sphere is sampled at this rate (several samples a tick
                          above the control rate), seen through the runtime's ballistic
                          fit of the samples (0: its state every control tick)
tracker_noise_mm    mm    noise (s.d. per axis) of each position sample
dropout             1     the share of tracker samples lost
damping_scale       1     joint damping (the servos' back-EMF: warm or low-voltage)
kp_scale            1     the servos' position gain
mass_scale          1     every body part's mass
armature_scale      1     the joints' reflected rotor inertia
action_delay_ticks  tick  the policy's targets reach the servos this many ticks late
servo_delay_ms      ms    the motors follow their servos' setpoints this late, under a
                          tick, in whole physics steps of the twin (10 ms on the rig's):
                          what ``hil identify`` fits as ``delay`` (no randomised range)
jitter_ms           ms    each control tick lasts the period +- up to this much
==================  ====  ==========================================================

Ranges and why: docs/training.md ("The rig as it really is").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from sim.ballistic import FIT_WINDOW_S, MAX_SAMPLES, MIN_SAMPLES, STALE_S, fit_ballistic
from sim.geometry import GRAVITY


@dataclass(frozen=True)
class Perturbation:
    """One fixed set of changes (see the module's table); the defaults change nothing."""

    latency_ms: float = 0.0
    estimator_latency_ms: float = 0.0
    tracker_hz: float = 0.0
    tracker_noise_mm: float = 0.0
    dropout: float = 0.0
    damping_scale: float = 1.0
    kp_scale: float = 1.0
    mass_scale: float = 1.0
    armature_scale: float = 1.0
    action_delay_ticks: int = 0
    servo_delay_ms: float = 0.0
    jitter_ms: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"perturbation {f.name}={value}: must be finite and >= 0")
        for name in ("damping_scale", "kp_scale", "mass_scale", "armature_scale"):
            if getattr(self, name) <= 0:
                raise ValueError(f"perturbation {name}={getattr(self, name)}: must be > 0")
        if self.dropout >= 1:
            raise ValueError(f"perturbation dropout={self.dropout}: must be below 1")
        if self.action_delay_ticks != int(self.action_delay_ticks):
            raise ValueError(f"perturbation action_delay_ticks={self.action_delay_ticks}: "
                             "must be a whole number of ticks")

    def draw(self, rng: np.random.Generator) -> Perturbation:
        """Return this perturbation (it draws nothing)."""
        return self

    def varies(self, name: str) -> bool:
        """Return whether field ``name`` differs from no change."""
        return bool(getattr(self, name) != getattr(Perturbation(), name))

    @property
    def changes(self) -> dict[str, float]:
        """Return the fields that differ from no change, by name."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if self.varies(f.name)}

    @property
    def label(self) -> str:
        """Return ``NAME=VALUE,...`` of the changes, or ``clean``."""
        return ",".join(f"{k}={v:g}" for k, v in self.changes.items()) or "clean"


PERTURBATION_NAMES = tuple(f.name for f in dataclasses.fields(Perturbation))


def parse_perturbations(specs: Sequence[str]) -> Perturbation:
    """Return the perturbation of ``NAME=VALUE`` specs (``latency_ms=40``); a bad spec
    raises ValueError naming it and the valid names."""
    values: dict[str, float | int] = {}
    for spec in specs:
        name, sep, text = spec.partition("=")
        if not sep or name not in PERTURBATION_NAMES:
            raise ValueError(f"bad perturbation {spec!r}: write NAME=VALUE with NAME one of "
                             f"{', '.join(PERTURBATION_NAMES)}")
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"bad perturbation {spec!r}: {text!r} is not a number") from None
        values[name] = _as_field(name, value) if value.is_integer() else value
    try:
        return Perturbation(**values)  # type: ignore[arg-type]
    except ValueError as exc:
        raise ValueError(f"bad perturbation {' '.join(specs)}: {exc}") from None


ROBUSTNESS_MATRIX: tuple[tuple[str, Perturbation], ...] = (
    ("clean", Perturbation()),
    ("latency 40 ms", Perturbation(latency_ms=40)),
    ("latency 80 ms", Perturbation(latency_ms=80)),
    ("tracker 30 Hz", Perturbation(tracker_hz=30)),
    ("tracker 60 Hz, 10 mm", Perturbation(tracker_hz=60, tracker_noise_mm=10)),
    ("tracker 30 Hz, 20 mm", Perturbation(tracker_hz=30, tracker_noise_mm=20)),
    ("dropout 20%", Perturbation(tracker_hz=60, dropout=0.2)),
    ("damping x0.7", Perturbation(damping_scale=0.7)),
    ("damping x1.5", Perturbation(damping_scale=1.5)),
    ("damping x2", Perturbation(damping_scale=2.0)),
    ("kp x0.7", Perturbation(kp_scale=0.7)),
    ("kp x1.3", Perturbation(kp_scale=1.3)),
    ("mass x0.8", Perturbation(mass_scale=0.8)),
    ("mass x1.2", Perturbation(mass_scale=1.2)),
    ("armature x1.2", Perturbation(armature_scale=1.2)),
    ("action delay 1 tick", Perturbation(action_delay_ticks=1)),
    ("action delay 2 ticks", Perturbation(action_delay_ticks=2)),
    ("jitter 5 ms", Perturbation(jitter_ms=5)),
)
"""The robustness matrix: one change at a time, each at the edge of the training ranges."""


@dataclass(frozen=True)
class Randomization:
    """Ranges ``(low, high)`` each episode's perturbation is drawn from, uniformly
    (``action_delay_ticks``: a whole number in the range; ``tracker_hz`` 0 in the range's
    place means the sphere's state every tick)."""

    latency_ms: tuple[float, float] = (0.0, 0.0)
    tracker_hz: tuple[float, float] = (0.0, 0.0)
    tracker_noise_mm: tuple[float, float] = (0.0, 0.0)
    dropout: tuple[float, float] = (0.0, 0.0)
    damping_scale: tuple[float, float] = (1.0, 1.0)
    kp_scale: tuple[float, float] = (1.0, 1.0)
    mass_scale: tuple[float, float] = (1.0, 1.0)
    armature_scale: tuple[float, float] = (1.0, 1.0)
    action_delay_ticks: tuple[float, float] = (0.0, 0.0)
    jitter_ms: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            low, high = getattr(self, f.name)
            if low > high:
                raise ValueError(f"randomization {f.name}: need low <= high, got "
                                 f"[{low}, {high}]")
        self._edge(0), self._edge(1)  # each end is a valid perturbation

    def draw(self, rng: np.random.Generator) -> Perturbation:
        """Return one episode's perturbation drawn from ``rng``."""
        values: dict[str, float | int] = {}
        for f in dataclasses.fields(self):
            low, high = getattr(self, f.name)
            if f.name == "action_delay_ticks":
                values[f.name] = int(rng.integers(int(low), int(high) + 1))
            else:
                values[f.name] = float(rng.uniform(low, high))
        return Perturbation(**values)  # type: ignore[arg-type]

    def varies(self, name: str) -> bool:
        """Return whether some episode's field ``name`` may differ from no change."""
        default = getattr(Perturbation(), name)
        return bool(getattr(self, name) != (default, default))

    @property
    def bounds(self) -> Perturbation:
        """Return the largest perturbation of each field's range (what sizes buffers)."""
        return self._edge(1)

    def _edge(self, end: int) -> Perturbation:
        """Return the perturbation of every range's low (``end`` 0) or high (1) end."""
        return Perturbation(**{f.name: _as_field(f.name, getattr(self, f.name)[end])  # type: ignore[arg-type]
                               for f in dataclasses.fields(self)})


def _as_field(name: str, value: float) -> float | int:
    """Return ``value`` as ``Perturbation``'s field ``name`` holds it (ticks are whole)."""
    return int(value) if name == "action_delay_ticks" else value


class SeenSphere:
    """The sphere as ``n`` policies see it under their perturbations: late, sampled at the
    tracker's rate, noisy, with lost samples (batched; the true state goes in each tick).

    With a tracker rate, the tracker samples on its own clock (every ``1 / tracker_hz`` from
    the episode's start, several samples a tick above the control rate), each sample the
    true position ``latency`` before it arrives (the recorded tick before, carried along its
    arc) plus noise, and the sphere is seen as the runtime's estimator sees it: the ballistic fit
    (``sim.ballistic.fit_ballistic``) of the samples of the last ``FIT_WINDOW_S`` (at most
    ``MAX_SAMPLES``), refitted at each tick with new samples and carried along its arc
    between them; no sphere is seen while fewer than ``MIN_SAMPLES`` are in the window, nor
    once no sample has arrived for ``STALE_S`` (the next starts a new track, as the
    estimator's). The estimator's latency compensation is ``estimator_latency_ms`` (0:
    none, the sphere is seen late); its gate is left out (no tracker glitches are drawn).
    """

    def __init__(self, n: int, dt: float, steps: int, bounds: Perturbation) -> None:
        self.n, self.dt = n, dt
        self.active = (bounds.latency_ms > 0 or bounds.tracker_hz > 0
                       or bounds.estimator_latency_ms > 0)
        # A tick's samples were captured up to a tick and the latency before it.
        self.depth = math.ceil(bounds.latency_ms / 1000 / dt) + 3
        self.pos = np.zeros((n, self.depth, 3))
        self.vel = np.zeros((n, self.depth, 3))
        self.vis = np.zeros((n, self.depth), dtype=bool)
        self.latency = np.zeros(n)            # s
        self.compensated = np.zeros(n)        # s the view is carried ahead for the latency
        self.rate = np.zeros(n)               # Hz of the tracker; 0: the state every tick
        per_tick = math.ceil(bounds.tracker_hz * dt - 1e-9) + 1 if bounds.tracker_hz > 0 else 1
        self.noise = np.zeros((n, (steps + 1) * per_tick, 3))
        """Per tracker sample of the episode, in order: its position error, m."""
        self.lost = np.zeros((n, (steps + 1) * per_tick), dtype=bool)
        self.drawn = np.zeros(n, dtype=int)   # tracker samples taken this episode
        self.captured_at = np.zeros((n, MAX_SAMPLES))  # the samples in the window: s
        self.captured = np.zeros((n, MAX_SAMPLES, 3))  # and their positions, m
        self.tick = np.zeros(n, dtype=int)
        self.next_sample = np.zeros(n, dtype=int)  # the tracker's next sample's number
        self.held_pos = np.zeros((n, 3))
        self.held_vel = np.zeros((n, 3))
        self.held_at = np.zeros(n)
        self.samples = np.zeros(n, dtype=int)  # in the window
        self.seen_pos = np.zeros((n, 3))
        self.seen_vel = np.zeros((n, 3))
        self.seen_vis = np.zeros(n, dtype=bool)
        self.seen_position_sd = np.zeros(n)
        """(n,) m the seen position's standard error per axis (``SphereEstimate``'s: the
        latest fit's at its newest sample, plus the velocity's times the time since)."""
        self.seen_velocity_sd = np.zeros(n)
        """(n,) m/s the seen velocity's standard error per axis (the latest fit's; 0
        untracked)."""
        self.held_sd = np.zeros(n)  # the latest fit's position error at its newest sample, m

    def reset(self, i: int, p: Perturbation, rng: np.random.Generator) -> None:
        """Start simulation ``i``'s episode under ``p``, its noise drawn from ``rng``."""
        self.forget(np.array([i]))
        self.tick[i] = 0
        self.drawn[i] = 0
        self.latency[i] = p.latency_ms / 1000
        self.compensated[i] = p.estimator_latency_ms / 1000
        self.rate[i] = p.tracker_hz
        self.seen_position_sd[i] = self.seen_velocity_sd[i] = 0.0
        if p.tracker_hz > 0:
            count = self.noise.shape[1]
            self.noise[i] = rng.normal(size=(count, 3)) * (p.tracker_noise_mm / 1000)
            self.lost[i] = rng.random(count) < p.dropout

    def forget(self, ids: np.ndarray) -> None:
        """Make simulations ``ids`` see no sphere from now on, until the next throw."""
        self.vis[ids] = False
        self.seen_vis[ids] = False
        self.samples[ids] = 0

    def push(self, position: np.ndarray, velocity: np.ndarray, visible: np.ndarray) -> None:
        """Record every simulation's true sphere state (n, 3) m, m/s, (n,) bool of this
        tick, and update what each sees."""
        _push(position, velocity, np.asarray(visible, dtype=np.bool_), self.tick,
              self.latency, self.compensated, self.rate, self.noise, self.lost, self.drawn,
              self.dt, GRAVITY, self.pos, self.vel, self.vis, self.next_sample, self.captured_at,
              self.captured, self.held_pos, self.held_vel, self.held_at, self.samples,
              self.held_sd, self.seen_pos, self.seen_vel, self.seen_vis,
              self.seen_position_sd, self.seen_velocity_sd)

    def view(self, ids: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return what simulations ``ids`` see now: position (k, 3) m, velocity (k, 3) m/s,
        visible (k,) bool."""
        return self.seen_pos[ids], self.seen_vel[ids], self.seen_vis[ids]


@numba.njit(cache=True, nogil=True)
def _state_before(pos: np.ndarray, vel: np.ndarray, vis: np.ndarray, tick: int, dt: float,
                  back: float, gravity: np.ndarray, out_pos: np.ndarray,
                  out_vel: np.ndarray) -> bool:
    """Write one simulation's recorded sphere state ``back`` s before tick ``tick`` into
    ``out_pos``, ``out_vel`` (3,): the recorded tick at or before it, carried along its arc
    (exact in free flight); return whether the sphere was there (visible at both recorded
    ticks around it; slots from before the episode hold no sphere, ``forget``)."""
    depth = pos.shape[0]
    ticks_back = max(int(np.ceil(back / dt - 1e-9)), 0)
    tau = ticks_back * dt - back
    slot = (tick - ticks_back) % depth
    for a in range(3):
        out_pos[a] = pos[slot, a] + vel[slot, a] * tau + 0.5 * gravity[a] * tau * tau
        out_vel[a] = vel[slot, a] + gravity[a] * tau
    return vis[slot] and (tau < 1e-9 or vis[(slot + 1) % depth])


@numba.njit(cache=True, nogil=True)
def _push(position: np.ndarray, velocity: np.ndarray, visible: np.ndarray, tick: np.ndarray,
          latency: np.ndarray, compensated: np.ndarray, rate: np.ndarray, noise: np.ndarray,
          lost: np.ndarray, drawn: np.ndarray, dt: float, gravity: np.ndarray,
          pos: np.ndarray, vel: np.ndarray, vis: np.ndarray, next_sample: np.ndarray,
          captured_at: np.ndarray, captured: np.ndarray, held_pos: np.ndarray,
          held_vel: np.ndarray, held_at: np.ndarray, samples: np.ndarray, held_sd: np.ndarray,
          seen_pos: np.ndarray, seen_vel: np.ndarray, seen_vis: np.ndarray,
          seen_position_sd: np.ndarray, seen_velocity_sd: np.ndarray) -> None:
    """Advance ``SeenSphere`` one tick for every simulation (its arrays, in place)."""
    depth = pos.shape[1]
    late_pos, late_vel = np.empty(3), np.empty(3)
    sample_pos, sample_vel = np.empty(3), np.empty(3)
    for i in range(position.shape[0]):
        newest = tick[i] % depth
        pos[i, newest], vel[i, newest], vis[i, newest] = position[i], velocity[i], visible[i]
        now = tick[i] * dt
        seen = _state_before(pos[i], vel[i], vis[i], tick[i], dt, latency[i], gravity,
                             late_pos, late_vel)
        tracked = rate[i] > 0
        if tracked and not seen:  # what the tracker sampled until now held no sphere
            samples[i] = 0
            next_sample[i] = int(np.floor(now * rate[i] + 1e-9)) + 1
        elif tracked:
            added = False
            while next_sample[i] / rate[i] <= now + 1e-9:
                arrived = next_sample[i] / rate[i]
                next_sample[i] += 1
                k = min(drawn[i], noise.shape[1] - 1)
                drawn[i] += 1
                if lost[i, k] or not _state_before(pos[i], vel[i], vis[i], tick[i], dt,
                                                   now - arrived + latency[i], gravity,
                                                   sample_pos, sample_vel):
                    continue
                # The window, as the estimator's: the new sample in, the ones captured
                # before the window out (and the oldest of a full one).
                c = samples[i]
                if c and arrived - captured_at[i, c - 1] > STALE_S:
                    c = 0  # the track went stale: this sample starts a new one
                old = 0
                while old < c and captured_at[i, old] < arrived - FIT_WINDOW_S:
                    old += 1
                old += c - old == MAX_SAMPLES
                captured_at[i, :c - old] = captured_at[i, old:c].copy()
                captured[i, :c - old] = captured[i, old:c].copy()
                c -= old
                captured_at[i, c] = arrived
                for a in range(3):
                    captured[i, c, a] = sample_pos[a] + noise[i, k, a]
                samples[i] = c + 1
                held_at[i] = arrived
                added = True
            c = samples[i]
            if added and c >= 2:
                fit_pos, fit_vel, _, pos_sd, vel_sd = fit_ballistic(
                    captured_at[i, :c] - held_at[i], captured[i, :c], gravity)
                held_pos[i, :] = fit_pos
                held_vel[i, :] = fit_vel
                held_sd[i] = pos_sd
                seen_velocity_sd[i] = vel_sd
            elif added:  # one sample: where it was, nothing yet of how it moves
                held_pos[i, :] = captured[i, 0]
                held_vel[i, :] = 0.0
                held_sd[i] = seen_velocity_sd[i] = np.inf
        # A tracked sphere: its last sample's fit carried along its arc to now, and on by
        # the latency the estimator makes up for (as the late state is, untracked).
        age = (now - held_at[i] if tracked else 0.0) + compensated[i]
        for a in range(3):
            base_pos = held_pos[i, a] if tracked else late_pos[a]
            base_vel = held_vel[i, a] if tracked else late_vel[a]
            seen_pos[i, a] = base_pos + base_vel * age + 0.5 * gravity[a] * age**2
            seen_vel[i, a] = base_vel + gravity[a] * age
        if tracked:
            seen_position_sd[i] = held_sd[i] + age * seen_velocity_sd[i]
        seen_vis[i] = seen and (not tracked or (samples[i] >= MIN_SAMPLES
                                                and now - held_at[i] <= STALE_S))
        tick[i] += 1


class TwinChanges:
    """Writes each simulation's servo and body changes into its batch's model fields.

    Only the fields some episode may change are made per-simulation (``expand``), so an
    unperturbed batch steps the shared model. The masses scale together, so each body's
    subtree mass scales with them and no ``mj_setConst`` is needed (the constants it would
    change only scale the constraint solver's tolerances).
    """

    def __init__(self, twin: Any, batch: Any, variation: Perturbation | Randomization) -> None:
        m = twin.model
        self.act, self.dof = twin.actuators, twin.joint_dof
        ball_body = int(m.geom_bodyid[twin.ball_geom])
        self.bodies = np.array([b for b in range(1, m.nbody) if b != ball_body])
        self.fields: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        wanted = {"kp_scale": ("actuator_gainprm", "actuator_biasprm"),
                  "damping_scale": ("dof_damping",), "armature_scale": ("dof_armature",),
                  "mass_scale": ("body_mass", "body_subtreemass")}
        for name, fields in wanted.items():
            if variation.varies(name):
                for field in fields:
                    self.fields[field] = (batch.expand(field), getattr(m, field).copy())
        self.ball_mass = float(m.body_mass[ball_body])

    def apply(self, i: int, p: Perturbation) -> None:
        """Give simulation ``i`` the changes of ``p``."""
        f = self.fields
        if "actuator_gainprm" in f:
            (gain, gain0), (bias, bias0) = f["actuator_gainprm"], f["actuator_biasprm"]
            gain[i, self.act, 0] = gain0[self.act, 0] * p.kp_scale
            bias[i, self.act, 1] = bias0[self.act, 1] * p.kp_scale
        if "dof_damping" in f:
            damping, damping0 = f["dof_damping"]
            damping[i, self.dof] = damping0[self.dof] * p.damping_scale
        if "dof_armature" in f:
            armature, armature0 = f["dof_armature"]
            armature[i, self.dof] = armature0[self.dof] * p.armature_scale
        if "body_mass" in f:
            (mass, mass0), (subtree, subtree0) = f["body_mass"], f["body_subtreemass"]
            mass[i, self.bodies] = mass0[self.bodies] * p.mass_scale
            subtree[i, self.bodies] = subtree0[self.bodies] * p.mass_scale
            subtree[i, 0] = mass0[self.bodies].sum() * p.mass_scale + self.ball_mass
