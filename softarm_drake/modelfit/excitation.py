"""The designed excitation of the excitation experiment
(``docs/model_fit.md``): holds, steps, ramps and combined moves of the
five channels, inside the pressure limits.

The reachable workspace is the set of rest poses of admissible pressures,
so commands inside the limits keep the arm inside it; the design also keeps
antagonistic bellows (b1/b3, b2/b4) from being driven together, which would
only stiffen the joint. Levels are fractions of each channel's limit, so one
design serves any limit set.

Sections (about 7.6 minutes in all at the defaults):

1. settle at a mid ``pea`` level, its last :data:`PEA_VENT_S` vented
   (excluded from the fit's residuals and from the settled holds); then the
   valves' dead zones: each channel alone through a staircase of short holds
   from 1.5 to 6 kPa (absolute: dead zones are a few kPa whatever the
   limits), where a valve starts to deliver. The ``pea`` staircase starts
   from an empty chamber: had it followed the settle's 12.5 kPa, the
   chamber would still be exhausting through its first levels, and a
   1.5 kPa dead zone was fitted as 2.3 kPa (``docs/model_fit.md``,
   "The valves");
2. statics of ``pea``: holds at seven levels from below the fold preload to
   the limit, bellows empty;
3. statics of the bellows: each at three levels, and each pair of
   neighbours together near their limit (the largest, diagonal bends), at
   two ``pea`` levels (the gravity moment grows with length, the bending
   stiffness does not);
4. dynamics: ``pea`` steps up and down (:data:`PEA_STEPS`, the last to
   vented), a slow ``pea`` ramp up from empty and down to empty
   (hysteresis; the only commands under the staircase's first level, where
   a smaller dead zone shows), bellows steps and a ramp;
5. combined bending and extension (150 s): a seeded random sequence of
   poses, ``pea`` with one or two adjacent bellows, each reached by a
   ramp of 0.5–1.5 s and held 1.5–3 s. The fit's held-out part (its last
   30 %) is most of it, and its first 20 s or so are in the estimation
   part: a fit sees the diagonal bends it is judged on (the sections
   before drive one bellows at a time), and the held-out error measures
   the model on moves like a controller's (a step from a full bend to the
   opposite one swings the tip at over 1 m/s, where 20 ms of timing is
   20 mm: a figure about one swing's timing, not the workspace;
   ``docs/model_fit.md``, "The experiment").
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from softarm_drake.errors import InputError

#: the staircase that finds each valve's dead zone (Pa), and its holds (s)
DEAD_ZONE_LEVELS_PA = (1500.0, 2000.0, 2500.0, 3000.0, 3500.0, 4000.0, 4500.0, 5000.0, 6000.0)
DEAD_ZONE_HOLD_S = 0.6

#: the start-up section (s), excluded from the fit's residuals and settled holds,
#: and how long its end is vented (the pea staircase after it starts from empty)
SETTLE_SECTION_S = 10.0
PEA_VENT_S = 4.0

#: the pea steps' levels, as fractions of its limit: up and down, ending vented
PEA_STEPS = (0.8, 0.3, 1.0, 0.1, 0.6, 0.0)

#: the level of each of two neighbouring bellows in the statics' diagonal holds (the
#: workspace's largest bends, which the combined section reaches: a fit judged on
#: them must have seen them, a learnt correction above all)
DIAGONAL_LEVEL = 0.95

#: bellows pairs that bend the joint in opposite directions (b1/b3: y, b2/b4: x)
ANTAGONIST = {1: 3, 3: 1, 2: 4, 4: 2}

#: the combined section: each random pose is reached by a ramp of this many
#: seconds, then held this long (uniformly drawn)
COMBINED_RAMP_S = (0.5, 1.5)
COMBINED_HOLD_S = (1.5, 3.0)


def _bend_ramp(p0, p1, steps: int) -> np.ndarray:
    """Commands (steps, 5) from ``p0`` to ``p1`` (the last row is ``p1``),
    linear in the ``pea`` pressure and in each antagonistic pair's
    difference (b1 − b3, b2 − b4): a bend that changes sides passes
    through straight, so the two bellows of a pair are never driven
    together."""
    s = (np.arange(1, steps + 1) / steps)[:, None]
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)

    def pairs(p):
        return np.array([p[0], p[1] - p[3], p[2] - p[4]])

    a = (1 - s) * pairs(p0) + s * pairs(p1)
    out = np.zeros((steps, 5))
    out[:, 0] = a[:, 0]
    out[:, 1], out[:, 3] = np.maximum(a[:, 1], 0.0), np.maximum(-a[:, 1], 0.0)
    out[:, 2], out[:, 4] = np.maximum(a[:, 2], 0.0), np.maximum(-a[:, 2], 0.0)
    return out


@dc.dataclass
class Design:
    t: np.ndarray  # (n,) s, uniform
    commands: np.ndarray  # (n, 5) Pa: pea, b1..b4
    sections: list  # [(name, t_start, t_end)]
    #: where each hold, step or ramp starts (s): the points an interrupted
    #: experiment resumes from (:func:`resumed`)
    starts: np.ndarray = dc.field(default_factory=lambda: np.zeros(0))

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] + self.dt)


def settle_commands(limits_pa, dt: float) -> np.ndarray:
    """The start-up section's commands: a mid ``pea`` level, then vented for
    the last :data:`PEA_VENT_S` (module docstring, section 1)."""
    lim = np.asarray(limits_pa, dtype=float)
    mid = np.zeros((int(round((SETTLE_SECTION_S - PEA_VENT_S) / dt)), 5))
    mid[:, 0] = 0.5 * lim[0]
    return np.vstack([mid, np.zeros((int(round(PEA_VENT_S / dt)), 5))])


def resumed(design: Design, from_s: float, limits_pa) -> Design:
    """The rest of ``design`` from its step or hold starting at ``from_s``
    (one of ``design.starts``), after a start-up section of its own: the
    arm comes to a resumed experiment from wherever the interruption left
    it (vented, for a while), and the settle brings it to the state the
    design's start-up does, whatever that was. The fit leaves each part's
    settle out as it does the first (the record's ``settle`` column,
    ``docs/model_fit.md``, "An interrupted experiment")."""
    hits = np.flatnonzero(np.isclose(design.starts, from_s, atol=0.25 * design.dt))
    if not hits.size:
        raise InputError(f"{from_s:g} s is not where a step or hold of the excitation starts")
    row = int(round(design.starts[hits[0]] / design.dt))
    settle = settle_commands(limits_pa, design.dt)
    commands = np.vstack([settle, design.commands[row:]])
    shift = len(settle) * design.dt - row * design.dt
    sections = [("settle", 0.0, len(settle) * design.dt)]
    for name, a, b in design.sections:
        if b > row * design.dt + 1e-9:
            sections.append((name, max(a, row * design.dt) + shift, b + shift))
    starts = np.r_[0.0, design.starts[design.starts >= row * design.dt - 1e-9] + shift]
    return Design(t=np.arange(len(commands)) * design.dt, commands=commands, sections=sections, starts=starts)


def design(
    limits_pa, *, dt: float = 0.05, hold_s: float = 6.0, seed: int = 0, combined_s: float = 150.0
) -> Design:
    """The excitation for channel limits ``limits_pa`` (5,) sampled at ``dt``."""
    lim = np.asarray(limits_pa, dtype=float)
    if lim.shape != (5,) or not np.all(np.isfinite(lim)) or np.any(lim <= 0):
        raise InputError(f"pressure limits must be 5 positive pressures, got {limits_pa!r}")
    if not (dt > 0 and hold_s > 4 * dt):
        raise InputError("the excitation needs dt > 0 and holds of several samples")
    rng = np.random.default_rng(seed)
    segs: list[tuple[str, np.ndarray]] = []  # (section, commands at dt)

    def hold(p, seconds):
        return np.repeat(np.asarray(p, float)[None, :], int(round(seconds / dt)), axis=0)

    def ramp(p0, p1, seconds):
        s = np.linspace(0.0, 1.0, int(round(seconds / dt)))[:, None]
        return (1 - s) * np.asarray(p0, float) + s * np.asarray(p1, float)

    pea_mid = 0.5 * lim[0]
    base = np.array([pea_mid, 0, 0, 0, 0])
    segs.append(("settle", settle_commands(lim, dt)))
    for ch in range(5):  # the dead zones: pea from empty, a bellows with the arm half extended
        rest = np.zeros(5) if ch == 0 else base.copy()
        for level in DEAD_ZONE_LEVELS_PA:
            p = rest.copy()
            p[ch] = min(level, lim[ch])
            segs.append(("valves: dead zones", hold(p, DEAD_ZONE_HOLD_S)))
        segs.append(("valves: dead zones", hold(rest, 1.0)))
    for f in (0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0):
        segs.append(("statics: pea", hold([f * lim[0], 0, 0, 0, 0], hold_s)))
    for pea in (0.25, 1.0):  # two extensions: bending stiffness and the gravity moment (∝ length) apart
        segs.append(("statics: bellows", hold([pea * lim[0], 0, 0, 0, 0], hold_s)))
        for ch in range(1, 5):
            for f in (0.35, 0.65, 0.95):
                p = np.zeros(5)
                p[0] = pea * lim[0]
                p[ch] = f * lim[ch]
                segs.append(("statics: bellows", hold(p, 4.0)))
        for ch in range(1, 5):  # the largest bends: two neighbours together (never the antagonist)
            p = np.zeros(5)
            p[0] = pea * lim[0]
            p[ch] = DIAGONAL_LEVEL * lim[ch]
            p[ch % 4 + 1] = DIAGONAL_LEVEL * lim[ch % 4 + 1]
            segs.append(("statics: bellows", hold(p, 4.0)))
    for f in PEA_STEPS:  # steps up and down from the previous level
        segs.append(("dynamics: pea steps", hold([f * lim[0], 0, 0, 0, 0], 4.0)))
    segs.append(("dynamics: pea ramp", ramp(np.zeros(5), [lim[0], 0, 0, 0, 0], 10.0)))
    segs.append(("dynamics: pea ramp", ramp([lim[0], 0, 0, 0, 0], np.zeros(5), 10.0)))
    for ch in range(1, 5):
        for f in (0.9, 0.0):
            p = base.copy()
            p[ch] = f * lim[ch]
            segs.append(("dynamics: bellows steps", hold(p, 3.0)))
    up = base.copy()
    up[2] = lim[2]
    segs.append(("dynamics: bellows ramp", ramp(base, up, 5.0)))
    segs.append(("dynamics: bellows ramp", ramp(up, base, 5.0)))
    t_comb = 0.0
    previous = segs[-1][1][-1]
    while t_comb < combined_s:
        p = np.zeros(5)
        p[0] = rng.uniform(0.15, 1.0) * lim[0]
        first = int(rng.integers(1, 5))
        p[first] = rng.uniform(0.2, 1.0) * lim[first]
        if rng.random() < 0.5:  # a neighbour, never the antagonist
            second = first % 4 + 1
            p[second] = rng.uniform(0.2, 1.0) * lim[second]
        ramp_s, hold_s_ = float(rng.uniform(*COMBINED_RAMP_S)), float(rng.uniform(*COMBINED_HOLD_S))
        segs.append(("combined", _bend_ramp(previous, p, max(1, int(round(ramp_s / dt))))))
        segs.append(("combined", hold(p, hold_s_)))
        previous = p
        t_comb += ramp_s + hold_s_
    commands = np.vstack([c for _, c in segs])
    commands = np.clip(commands, 0.0, lim)
    for ch, other in ANTAGONIST.items():
        assert not np.any((commands[:, ch] > 0) & (commands[:, other] > 0))
    t = np.arange(len(commands)) * dt
    sections, starts, at = [], [], 0
    for name, c in segs:
        starts.append(at * dt)
        if sections and sections[-1][0] == name:
            sections[-1] = (name, sections[-1][1], (at + len(c)) * dt)
        else:
            sections.append((name, at * dt, (at + len(c)) * dt))
        at += len(c)
    return Design(t=t, commands=commands, sections=sections, starts=np.asarray(starts))
