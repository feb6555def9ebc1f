"""The [MEE25] reproduction (``docs/identification.md``): the paper's G(s), PID, FOPID and
MPC, and the paper's Tables 1 and 2 beside ours.

The paper's loops were continuous (Simulink); so are our PID and FOPID loops
here (python-control, exact LTI step responses). MPC is sampled (1 ms) and
runs as the MpcController LeafSystem against G(s) as a continuous Drake
LinearSystem; G is biproper, so its feedthrough is handled as in
:func:`softarm_drake.controllers.mpc.strictly_proper`.
"""

import control as ct
import numpy as np

from softarm_drake.controllers import fractional as fr
from softarm_drake.controllers.settings import FopidGains, MpcParams, OustaloupParams

#: G(s) = (5.75e4 s² + 3.667e4) / (s² + 0.008232 s + 0.0001312)
PAPER_G_NUM = [5.75e4, 0.0, 3.667e4]
PAPER_G_DEN = [1.0, 0.008232, 0.0001312]
PAPER_PID = {"kp": 6.377e-11, "ki": 0.00599, "kd": 40.956, "n": 16.541}
PAPER_FOPID = FopidGains(kp=50.0, ki=100.0, kd=0.5, lam=0.8, mu=0.5)
PAPER_MPC_DT = 0.001
#: the paper's MPC: p 10, m 2, Σ(y - r)² + Σ Δu²; it gives no limits, ours
#: (|u| <= 10, |Δu| <= 1 per ms, in G's input units) never bind on a unit step
PAPER_MPC = MpcParams(
    prediction_horizon=10,
    control_horizon=2,
    output_weight=1.0,
    move_weight=1.0,
    u_min=-10.0,
    u_max=10.0,
    du_max=1.0,
)

#: the paper's tables, as printed (``docs/identification.md``)
PAPER_TABLE = {
    "pid": {
        "ISE": 115.2,
        "IAE": 274.0,
        "ITAE": 273300.0,
        "RMSE": 0.2113,
        "rise_time_s": 56.82,
        "settling_time_s": 1590.0,
        "overshoot_percent": 1.994,
    },
    "mpc": {
        "ISE": 0.066320,
        "IAE": 0.185100,
        "ITAE": 0.952400,
        "RMSE": 0.000012,
        "rise_time_s": 0.003232,
        "settling_time_s": 1.2693,
        "overshoot_percent": 71.591,
    },
    "fopid": {
        "ISE": 1.771e-14,
        "IAE": 3.678e-08,
        "ITAE": -2.727e-08,
        "RMSE": 1.689e-08,
        "rise_time_s": 0.003874,
        "settling_time_s": 0.002324,
        "overshoot_percent": 0.505,
    },
}


def paper_plant() -> ct.TransferFunction:
    return ct.tf(PAPER_G_NUM, PAPER_G_DEN)


def continuous_loop(controller: ct.LTI, t: np.ndarray, r: float):
    """(y, u) of the continuous unity-feedback loop for a step r."""
    g = ct.ss(paper_plant())
    c = ct.ss(controller)
    loop_y = ct.feedback(ct.series(c, g), 1)
    loop_u = ct.feedback(c, g)
    _, y = ct.step_response(loop_y, t)
    _, u = ct.step_response(loop_u, t)
    return r * np.squeeze(y), r * np.squeeze(u), loop_y


def paper_controllers():
    """The paper's PID and FOPID as continuous systems."""
    pid = fr.pid_tf(PAPER_PID["kp"], PAPER_PID["ki"], PAPER_PID["kd"], PAPER_PID["n"])
    fopid = fr.fopid_ss(PAPER_FOPID, OustaloupParams())
    return {"pid": pid, "fopid": fopid}


def least_damped_pole(controller) -> complex:
    """The closed-loop pole of ``controller`` with G nearest the imaginary axis."""
    cl = ct.feedback(ct.series(ct.ss(controller), ct.ss(paper_plant())), 1)
    p = ct.poles(cl)
    return complex(p[np.argmax(p.real)])


def loop_stability(controller, rel_tol: float = 1e-6) -> str:
    """``"stable"``, ``"marginal"`` (a pole within ``rel_tol`` |p| of the
    imaginary axis: numerically undecidable) or ``"unstable"``."""
    p = least_damped_pole(controller)
    if abs(p.real) <= rel_tol * max(abs(p), 1e-12):
        return "marginal"
    return "stable" if p.real < 0 else "unstable"


def explain_differences(rows: dict) -> list[str]:
    """Where and why our numbers differ from the paper's, from the computed
    rows (``rows[name]`` has the metric keys) and the models themselves."""

    def f(v):
        return "—" if v is None else f"{v:.3g}"

    hf = PAPER_G_NUM[0] * PAPER_PID["kd"] * PAPER_PID["n"]
    ours, paper = rows["pid"], PAPER_TABLE["pid"]
    notes = [
        "The paper's tables are not self-consistent: its FOPID ITAE is negative (ITAE integrates "
        "t·|e| >= 0) and its FOPID settles (0.0023 s) before it rises (0.0039 s). Ours come from one "
        "function (`simulation/metrics.py: step_metrics`), tested against `control.step_info`.",
        f"PID: G(s) is biproper (high-frequency gain {PAPER_G_NUM[0]:.3g}) and the paper's PID has "
        f"high-frequency gain K_d N = {PAPER_PID['kd'] * PAPER_PID['n']:.4g}, so the loop gain at t = 0+ is "
        f"{hf:.3g} and the output jumps to {hf / (1 + hf):.9f} of the step at once: our rise time "
        f"{f(ours['rise_time_s'])} s and ISE {f(ours['ISE'])} against the paper's "
        f"{paper['rise_time_s']} s and "
        f"{paper['ISE']}. The paper's PID figures cannot come from the printed G and gains (they would "
        "need a "
        "slower plant, a saturated actuator or another implementation).",
    ]
    slow = {name: least_damped_pole(c) for name, c in paper_controllers().items()}
    notes.append(
        f"Both loops are only marginally stable: G's zeros sit on the imaginary axis "
        f"(±{np.sqrt(PAPER_G_NUM[2] / PAPER_G_NUM[0]):.4g}j) and a high loop gain pulls two "
        "closed-loop poles "
        f"onto them (PID {slow['pid'].real:.2g} ± {abs(slow['pid'].imag):.4g}j, FOPID "
        f"{slow['fopid'].real:.2g} "
        f"± {abs(slow['fopid'].imag):.4g}j rad/s: real parts at the numerical noise floor). The near "
        "pole-zero "
        "cancellation keeps that ringing far below the 2 % band, but a plant with slightly different zeros "
        "could ring or diverge; the paper does not mention it."
    )
    fo, fp = rows["fopid"], PAPER_TABLE["fopid"]
    notes.append(
        f"FOPID: with Oustaloup's filters (FOMCON's 1e-3..1e3 rad/s, N = 5) the printed gains also put a "
        "large feedthrough (K_p + K_d ω_h^μ ≈ "
        f"{PAPER_FOPID.kp + PAPER_FOPID.kd * 1e3**PAPER_FOPID.mu:.3g}) in "
        f"front of G, so the output is on the reference from the first instant: our ISE {f(fo['ISE'])}, the "
        f"paper's {fp['ISE']}, the same order; the exact value depends on the approximation's band."
    )
    mo, mp = rows["mpc"], PAPER_TABLE["mpc"]
    notes.append(
        "MPC (1 ms, p = 10, m = 2, unit weights): G's feedthrough makes a move of about "
        f"1/{PAPER_G_NUM[0]:.3g} "
        f"enough to reach the step, which costs almost nothing in ΣΔu², so our MPC is on the reference after "
        f"one sample (ISE {f(mo['ISE'])}: the first sample's error), with overshoot "
        f"{f(mo['overshoot_percent'])} %. "
        f"The paper's {mp['overshoot_percent']} % overshoot and {mp['settling_time_s']} s settling need a "
        "different prediction model, weights or constraints than the ones it states."
    )
    return notes
