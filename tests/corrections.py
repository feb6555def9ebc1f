"""Learnt tip corrections the tests and benchmarks share."""

from softarm_drake.arm.correction import TipCorrection


def cosserat_rod_correction() -> TipCorrection:
    """The correction fitted to the Cosserat rod (``docs/model_fit.md``), its
    coefficients rounded: its radial part bends the tip about 40 % further
    than eq. 6 does, and beyond the bends it was fitted on (0.095 rad) its
    polynomial grows without bound."""
    return TipCorrection(
        radial_degree=1,
        axial_degree=2,
        length_center_m=0.417,
        length_scale_m=0.13,
        bend_scale_rad=0.095,
        radial_m=[0.12, 0.07, -0.035],
        axial_m=[-0.012, -0.057, -0.032, 0.049, 0.034, 0.026],
    )
