"""Settings of the Cosserat-rod arm (:mod:`softarm_drake.arm.cosserat`), in a
light module: loading a scenario imports no Drake system and no PyElastica."""

import dataclasses as dc
import math

from softarm_drake.errors import require_positive

N_CHANNELS = 5


@dc.dataclass
class CosseratArmParams:
    """The Cosserat-rod arm (SI units). Defaults: the paper's workspace
    (rest tip 0.574 m, about 0.99 m at 20 kPa, about ±0.2 m of bend)."""

    n_elements: int = 12
    """Rod elements: PEA1, PBA and PEA2 take ``pea_elements``,
    ``n_elements - 2 pea_elements`` and ``pea_elements``."""

    pea_elements: int = 5
    """Elements of each PEA."""

    rest_length_m: float = 0.574
    """Length of the rod at 0 Pa (equal elements; the tip is its end)."""

    radius_m: float = 0.025
    """Rod radius (the PEAs' outer radius)."""

    density_kg_m3: float = 133.0
    """Mean density of the printed structure (about 0.15 kg of arm)."""

    pea_youngs_modulus_pa: float = 2e6
    """Bending stiffness of the PEA segments (the stretch is set by pressure)."""

    pba_youngs_modulus_pa: float = 1.8e5
    """Bending stiffness of the PBA (its first mode near 1.5 Hz)."""

    shear_ratio: float = 1.0 / 3.0
    """Shear modulus as a fraction of Young's modulus."""

    axial_ratio: float = 0.15
    """Stretch and shear stiffness of the rod as a fraction of the PEAs' Young's
    modulus (a hollow, folded structure is far softer in stretch than in bending)."""

    damping_per_s: float = 4.0
    """PyElastica's uniform analytical linear damping (1/s): every velocity decays at this rate."""

    preload_pa: float = 4.0e3
    """No PEA extension below this pressure (the folded origami)."""

    rated_pressure_pa: float = 20e3
    """The pressure of ``full_stretch`` and ``full_bend_curvature``."""

    full_stretch: float = 0.82
    """PEA rest stretch (length / rest length - 1) at the rated pressure."""

    stretch_exponent: float = 0.8
    """Power of the pressure-stretch law above the preload."""

    full_bend_curvature_1_m: float = 6.0
    """PBA rest curvature (1/m) for one bellows at the rated pressure."""

    stiffening_per_rated: float = 0.5
    """Relative stiffness increase of an actuated segment per rated pressure."""

    fill_time_constant_s: list[float] = dc.field(default_factory=lambda: [0.25, 0.08, 0.08, 0.08, 0.08])
    """Chamber fill time constant per channel (pea, b1..b4)."""

    exhaust_time_constant_s: list[float] = dc.field(default_factory=lambda: [0.5, 0.16, 0.16, 0.16, 0.16])
    """Chamber exhaust time constant per channel: slower than filling."""

    time_step_s: float = 2.5e-4
    """PyElastica's step (the station's tick is split into such steps)."""

    settle_s: float = 4.0
    """Simulated time the rod settles (with extra damping) when re-homed."""


def validate_cosserat(p: CosseratArmParams) -> None:
    """Raise ``ValueError`` naming the first bad field."""
    for f in dc.fields(p):
        v = getattr(p, f.name)
        vals = v if isinstance(v, list) else [v]
        if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in vals):
            raise ValueError(f"plant.rod.{f.name} must be finite, got {v!r}")
    if int(p.n_elements) != p.n_elements or int(p.pea_elements) != p.pea_elements:
        raise ValueError("plant.rod.n_elements and pea_elements must be integers")
    if p.pea_elements < 1 or p.n_elements - 2 * p.pea_elements < 1:
        raise ValueError("plant.rod: need pea_elements >= 1 and at least one PBA element")
    positive = (
        "rest_length_m",
        "radius_m",
        "density_kg_m3",
        "pea_youngs_modulus_pa",
        "pba_youngs_modulus_pa",
        "shear_ratio",
        "axial_ratio",
        "rated_pressure_pa",
        "full_stretch",
        "stretch_exponent",
        "time_step_s",
    )
    require_positive(p, positive, "plant.rod")
    for name in ("fill_time_constant_s", "exhaust_time_constant_s"):
        v = getattr(p, name)
        if len(v) != N_CHANNELS or min(v) <= 0:
            raise ValueError(f"plant.rod.{name} must be {N_CHANNELS} time constants > 0")
    if p.preload_pa < 0 or p.preload_pa >= p.rated_pressure_pa:
        raise ValueError("plant.rod.preload_pa must be in [0, rated_pressure_pa)")
    require_positive(p, ("damping_per_s", "stiffening_per_rated", "settle_s"), "plant.rod", allow_zero=True)
