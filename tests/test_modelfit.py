"""Fitting the arm model to an arm (``docs/model_fit.md``): the excitation
design, the open-loop simulation against the station's own step functions,
and the parameter fit on an arm that differs from the default model."""

import dataclasses as dc

import numpy as np
import pytest

from softarm_drake.arm import dynamics
from softarm_drake.arm.params import ArmParams, derive_model
from softarm_drake.errors import InputError
from softarm_drake.modelfit import excitation, openloop
from softarm_drake.modelfit import fit as modelfit
from softarm_drake.valves.proportional import ValveParams, target_pressure, valve_step

LIMITS = [25e3] * 5


def test_excitation_stays_inside_the_limits_and_never_drives_antagonists():
    d = excitation.design(LIMITS, dt=0.05)
    assert 180 <= d.duration_s <= 480  # a few minutes (7.6 at these limits)
    assert np.all(d.commands >= 0) and np.all(d.commands <= np.asarray(LIMITS))
    for a, b in ((1, 3), (2, 4)):
        assert not np.any((d.commands[:, a] > 0) & (d.commands[:, b] > 0))
    names = [s[0] for s in d.sections]
    assert names[0] == "settle" and "combined" in names and any(n.startswith("statics") for n in names)
    # every channel is held at several levels (statics) and moved (dynamics)
    for ch in range(5):
        assert len(np.unique(np.round(d.commands[:, ch]))) >= 4
    np.testing.assert_allclose(np.diff(d.t), 0.05)
    with pytest.raises(InputError, match="5 positive pressures"):
        excitation.design([25e3] * 4)


def test_the_statics_hold_the_largest_bends_the_combined_moves_reach_before_they_are_judged():
    """Each pair of neighbouring bellows is held near its limit at both
    statics extensions, in the estimation part: the combined section's
    diagonal bends (up to both neighbours at their limit) never lie beyond
    the bends a fit (and its learnt correction) has seen."""
    d = excitation.design(LIMITS, dt=0.05)
    statics = np.zeros(len(d.t), bool)
    for name, a, b in d.sections:
        statics |= (name == "statics: bellows") & (d.t >= a) & (d.t < b)
    c = d.commands[statics]
    level = excitation.DIAGONAL_LEVEL * LIMITS[1]
    for ch in range(1, 5):
        both = (c[:, ch] >= level - 1) & (c[:, ch % 4 + 1] >= level - 1)
        assert len(np.unique(np.round(c[both, 0]))) == 2, ch  # at both extensions
    split = d.t[0] + (1 - 0.3) * d.duration_s
    assert d.t[statics].max() < split
    # the largest bend command anywhere: no larger than the statics' own
    bend = np.hypot(d.commands[:, 1] - d.commands[:, 3], d.commands[:, 2] - d.commands[:, 4])
    assert bend.max() <= np.hypot(LIMITS[1], LIMITS[2]) and bend[statics].max() >= 0.95 * bend.max()


def test_the_combined_moves_ramp_between_poses_and_reach_into_the_estimation_part():
    """The combined section's random poses are reached by ramps (a bend that
    changes sides passes through straight, never driving a pair together),
    and the fit's default held-out part (the last 30 %) leaves its first
    moves, diagonal bends included, to the estimation part."""
    d = excitation.design(LIMITS, dt=0.05)
    start, end = next((a, b) for name, a, b in d.sections if name == "combined")
    rows = (d.t >= start) & (d.t < end)
    c = d.commands[rows]
    step = np.abs(np.diff(c, axis=0)).max(axis=1)
    assert step.max() < 0.5 * LIMITS[0]  # no jump from one pose to the next
    moving = step > 0
    assert 0.15 < moving.mean() < 0.6  # ramps and holds
    split = d.t[0] + (1 - 0.3) * d.duration_s
    estimation = c[d.t[rows] < split]
    assert len(estimation) * 0.05 >= 15.0
    diagonal = np.count_nonzero(estimation[:, 1:] > 0.2 * LIMITS[1], axis=1) == 2
    assert diagonal.any()
    ramp = excitation._bend_ramp([1e4, 2e4, 0, 0, 0], [2e4, 0, 0, 1e4, 5e3], 10)
    np.testing.assert_allclose(ramp[-1], [2e4, 0, 0, 1e4, 5e3])
    assert not np.any((ramp[:, 1] > 0) & (ramp[:, 3] > 0))
    np.testing.assert_allclose(ramp[:, 1] - ramp[:, 3], np.linspace(2e4, -1e4, 11)[1:])


def test_the_pea_meets_its_dead_zone_levels_from_an_empty_chamber():
    """The default arm through the datasheet's valves: when the pea
    staircase starts (after the settle's vented end) and when the pea ramp
    starts (after the pea steps' vented last), the pea chamber is empty and
    its command is vented, and the ramp commands levels under the
    staircase's first (the only record of a dead zone smaller than it). A
    staircase that starts on a chamber still exhausting from the settle
    reads the exhaust as a dead zone (a 1.5 kPa one was fitted as 2.3)."""
    d = excitation.design(LIMITS, dt=0.05)
    valves = ValveParams()
    n_sub = openloop.steps_per_row(0.05, 0.025)
    delivered = openloop.valve_outputs(valves, d.commands, 0.05, n_sub)
    _, p = openloop.simulate([derive_model(ArmParams())], delivered, 0.05, n_sub, len(d.t))
    settle = next(b for name, a, b in d.sections if name == "settle")
    assert settle == excitation.SETTLE_SECTION_S
    ramp_start = next(a for name, a, b in d.sections if name == "dynamics: pea ramp")
    ramp_end = next(b for name, a, b in d.sections if name == "dynamics: pea ramp")
    for t0 in (settle, ramp_start):
        k = int(round(t0 / 0.05))
        assert d.commands[k - 1, 0] == 0.0, t0  # the command before it: vented
        assert p[0, k, 0] < 50.0, (t0, p[0, k, 0])  # and the chamber empty
    ramp = d.commands[(d.t >= ramp_start) & (d.t < ramp_end), 0]
    below = (ramp > 0) & (ramp < excitation.DEAD_ZONE_LEVELS_PA[0])
    assert below.sum() >= 4 and ramp.min() == 0.0


def test_open_loop_simulation_is_the_station_step_by_step():
    """The compiled loop equals dynamics.step + valve_step called in the
    station's order (exactly), for every model of a batch."""
    valves = ValveParams()
    d = excitation.design(LIMITS, dt=0.05)
    rows = 400
    cmd = d.commands[:rows]
    n_sub = openloop.steps_per_row(0.05, 0.025)
    assert n_sub == 2
    delivered = openloop.valve_outputs(valves, cmd, 0.05, n_sub)
    models = [derive_model(ArmParams()), derive_model(dc.replace(ArmParams(), pea_gas_time_constant_s=0.3))]
    tip, pressure = openloop.simulate(models, delivered, 0.05, n_sub, rows)
    for b, m in enumerate(models):
        v = target_pressure(valves, cmd[0])
        x = dynamics.equilibrium_state(m, v)
        for r in range(rows):
            np.testing.assert_allclose(tip[b, r], dynamics.tip_position(m, x), atol=1e-12)
            np.testing.assert_allclose(pressure[b, r], x[dynamics.P], atol=1e-9)
            for _ in range(n_sub):
                x = dynamics.step(m, x, v, 0.025)
                v = valve_step(valves, v, cmd[r], 0.025)


def _record(real: ArmParams, seed=0, camera_every=4, real_valves: ValveParams | None = None):
    """An excitation record of ``real`` behind ``real_valves`` (default: the
    datasheet's), and the datasheet's valves the fit starts from."""
    valves = ValveParams()
    d = excitation.design(LIMITS, dt=0.05)
    n_sub = openloop.steps_per_row(0.05, 0.025)
    delivered = openloop.valve_outputs(real_valves or valves, d.commands, 0.05, n_sub)
    tip, p = openloop.simulate([derive_model(real)], delivered, 0.05, n_sub, len(d.t))
    rng = np.random.default_rng(seed)
    meas = tip[0] + rng.normal(0, 0.5e-3, tip[0].shape)
    meas[np.arange(len(d.t)) % camera_every != 0] = np.nan  # a 5 Hz camera
    return modelfit.Record(d.t, d.commands, meas, p[0] + rng.normal(0, 100, p[0].shape)), valves


@pytest.mark.slow
def test_fit_recovers_an_arm_that_differs_from_the_default():
    """A "real arm" 5 % shorter at full extension, with a 6 kPa fold preload,
    a faster elongation mode, a slower pea line, more bending damping and
    chambers that see less of the structure's volume change (pea 60 %,
    bellows 30 %): the held-out tip error falls from centimetres to the
    camera's noise, the determined parameters (the couplings among them,
    from the chamber readings) come back within 5 %, and the preload /
    gravity load pair, which lab-gravity data see only as a difference, is
    flagged."""
    real = dc.replace(
        ArmParams(),
        full_length_m=0.47,
        elongation_preload_pa=6000.0,
        elongation_natural_frequency_rad_s=10.0,
        pea_gas_time_constant_s=0.25,
        bending_damping_ratio=0.4,
        pea_volume_coupling=0.6,
        bellows_volume_coupling=0.3,
    )
    rec, valves = _record(real)
    r = modelfit.fit(rec, valves, ArmParams(), valves_from_data=False)  # the valves: their own test
    assert max(r.rmse_before_m) > 0.01
    assert max(r.rmse_after_m) <= 1e-3, r.rmse_after_m
    for name in r.names:
        if name in r.undetermined:
            continue
        assert getattr(r.fitted, name) == pytest.approx(getattr(real, name), rel=0.05), name
    assert "elongation_gravity_load_pa" in r.undetermined
    assert "elongation_preload_pa" in r.undetermined
    for name in modelfit.CHAMBER_PARAMETERS:
        assert name in r.names and name not in r.undetermined, name
    assert r.converged
    # no hysteresis in this arm: the structure without it is at the noise floor, so the
    # richer one is not even fitted (it could not earn its place)
    assert r.structure["kept"] == "without hysteresis" and len(r.structure["candidates"]) == 1
    assert r.structure["why"].startswith("hysteresis not tried"), r.structure["why"]
    assert (
        r.structure["mode_scaling"]["why"].startswith("not tried")
        and "bending_inertia_length_exponent" not in r.names
    )
    assert r.structure["nonlinear_elasticity"]["why"].startswith("not tried")
    assert not set(modelfit.ELASTICITY_PARAMETERS) & set(r.names)
    assert "hysteresis_pressure_pa" not in r.names and r.fitted.hysteresis_pressure_pa == 0.0
    assert r.verdict["verdict"] == "within noise"


@pytest.mark.slow
def test_rigid_chambers_that_exhaust_slowly_are_found_from_the_readings_from_the_coupled_start():
    """Chambers that are pure lags of their lines (couplings 0), exhausting
    2x (pea) and 1.5x (bellows) more slowly than they fill: fitted from the
    default arm (couplings 1, one resistance both ways), the chambers' own
    stage (which tries a rigid start beside the arm's couplings, and keeps
    whichever fits the readings better) brings the couplings back near 0,
    the exhaust ratios and gas lags within 5 %, the model within the noise.
    Which start wins is the stage's business; what it must find is asserted."""
    real = dc.replace(
        ArmParams(),
        pea_volume_coupling=0.0,
        bellows_volume_coupling=0.0,
        pea_gas_time_constant_s=0.6,  # a slower line: the lag the coupled arm's extension gave
        pea_gas_exhaust_ratio=2.0,
        bellows_gas_exhaust_ratio=1.5,
    )
    rec, valves = _record(real)
    r = modelfit.fit(rec, valves, ArmParams(), valves_from_data=False)
    assert max(r.rmse_after_m) <= 1e-3, r.rmse_after_m
    assert any(st["stage"].startswith("chambers (pressure readings") for st in r.stages), r.stages
    for name in ("pea_volume_coupling", "bellows_volume_coupling"):
        assert getattr(r.fitted, name) < 0.05, name
    for name in ("pea_gas_exhaust_ratio", "bellows_gas_exhaust_ratio", "pea_gas_time_constant_s"):
        assert getattr(r.fitted, name) == pytest.approx(getattr(real, name), rel=0.05), name
        assert name not in r.undetermined, name


@pytest.mark.slow
def test_geometry_is_fitted_only_when_asked_and_held_parameters_stay():
    """An arm 1 cm longer at rest: with the geometry fixed the fit compensates
    (and says nothing of length); asked to fit rest_length_m it finds it, and
    a held gravity load keeps its value while the preload becomes determined."""
    real = dc.replace(ArmParams(), rest_length_m=0.297, full_length_m=0.50, elongation_preload_pa=5500.0)
    rec, valves = _record(real, seed=3)
    fixed = modelfit.fit(rec, valves, ArmParams(), hysteresis=False, valves_from_data=False)
    assert "rest_length_m" not in fixed.names and fixed.fitted.rest_length_m == ArmParams().rest_length_m
    free = modelfit.fit(
        rec,
        valves,
        ArmParams(),
        hysteresis=False,
        also=("rest_length_m",),
        hold=("elongation_gravity_load_pa",),
        valves_from_data=False,
    )
    assert free.fitted.rest_length_m == pytest.approx(0.297, rel=0.01)
    assert free.fitted.elongation_gravity_load_pa == ArmParams().elongation_gravity_load_pa
    assert "elongation_gravity_load_pa" not in free.names
    assert free.fitted.elongation_preload_pa == pytest.approx(5500.0, rel=0.05)
    assert max(free.rmse_after_m) <= 1e-3
    with pytest.raises(InputError, match="not a scalar arm parameter"):
        modelfit.check_names(("bellows_flow_scale",), ())
    with pytest.raises(InputError, match="both name"):
        modelfit.check_names(("full_length_m",), ("full_length_m",))


#: the physics alone, in one structure, with the datasheet's valves: what the onset's tests fit
ONE_STRUCTURE = dict(
    hysteresis=False,
    mode_scaling=False,
    nonlinear_elasticity=False,
    valves_from_data=False,
    learnt_correction=False,
)


@pytest.mark.slow
def test_an_arm_whose_pressure_acts_past_an_onset_gets_it_when_asked():
    """An arm whose PEA pressure acts only past 3.8 kPa and sags on its
    spring when vented (a rest-strain PEA, as a Cosserat rod actuated
    through intrinsic strain is), the default model's fold preload nearly
    gone: with ``--fit-also elongation_onset_pa`` the fit (started from the
    fold preload moved to the onset, :func:`modelfit.fit.onset_start`) finds
    the onset within 5 % and follows the arm within the noise, through the
    onset too (the statics of a slow pea ramp from vented), where the fit
    without it misses by millimetres."""
    from softarm_drake.arm import statics

    real = dc.replace(
        ArmParams(), elongation_onset_pa=3800.0, elongation_preload_pa=300.0, elongation_gravity_load_pa=600.0
    )
    rec, valves = _record(real, seed=5)
    kw = ONE_STRUCTURE
    fold = modelfit.fit(rec, valves, ArmParams(), **kw)
    onset = modelfit.fit(rec, valves, ArmParams(), also=("elongation_onset_pa",), **kw)
    assert "elongation_onset_pa" in onset.names and "elongation_onset_pa" not in onset.undetermined
    assert onset.fitted.elongation_onset_pa == pytest.approx(3800.0, rel=0.05)
    assert max(onset.rmse_after_m) <= 1e-3, onset.rmse_after_m
    ramp = np.zeros((161, 5))
    ramp[:, 0] = np.linspace(0.0, 8e3, 161)  # across the onset, from vented

    def worst(r):  # the fitted model's static tip against the arm's, over the ramp (m)
        model = derive_model(r.fitted)
        return np.abs(
            statics.tip_from_pressures(model, ramp) - statics.tip_from_pressures(derive_model(real), ramp)
        ).max()

    assert worst(onset) < 1e-3 < 3e-3 < worst(fold), (worst(onset), worst(fold))
    # a preload the lab holds at its value stays there: the onset then starts from 0
    held = modelfit.fit(
        rec, valves, ArmParams(), also=("elongation_onset_pa",), hold=("elongation_preload_pa",), **kw
    )
    assert held.fitted.elongation_preload_pa == ArmParams().elongation_preload_pa
    assert "elongation_onset_pa" in held.names and "elongation_preload_pa" not in held.names


@pytest.mark.slow
def test_an_arm_whose_fold_holds_show_an_onset_gets_it_where_the_fold_asks():
    """An arm whose PEAs extend only past 5 kPa and sag under twice the
    default weight when vented: the default model misses its 5 kPa hold
    (just at the onset) by 8 mm, far beyond its other holds, while the
    held-out part (which never visits the fold) is within the noise. With
    ``actuation_onset=None`` (``--actuation-onset-auto``) the fit tries the
    actuation onset there by itself, finds it within 2 %, and keeps it because
    it mends that hold; on an arm with no onset it is not tried;
    ``actuation_onset=False`` forbids it, and is the default."""
    real = dc.replace(
        ArmParams(), elongation_onset_pa=5000.0, elongation_preload_pa=0.0, elongation_gravity_load_pa=1200.0
    )
    rec, valves = _record(real, seed=5)
    kw = ONE_STRUCTURE
    r = modelfit.fit(rec, valves, ArmParams(), actuation_onset=None, **kw)
    onset = r.structure["actuation_onset"]
    assert onset["kept"], onset
    assert "settled holds" in onset["why"] and "held-out" in onset["why"]
    assert r.fitted.elongation_onset_pa == pytest.approx(5000.0, rel=0.02)
    assert modelfit.far_holds(r.settled_holds, 0.5e-3) == []  # the fold's hold is mended
    assert max(r.rmse_after_m) <= 1e-3, r.rmse_after_m
    assert r.structure["candidates"][-1]["structure"].endswith("+ actuation onset")
    forbidden = modelfit.fit(rec, valves, ArmParams(), actuation_onset=False, **kw)
    assert forbidden.fitted.elongation_onset_pa == 0.0 and not forbidden.structure["actuation_onset"]["kept"]
    assert modelfit.at_the_fold(modelfit.far_holds(forbidden.settled_holds, 0.5e-3))
    plain, _ = _record(ArmParams(), seed=5)
    r = modelfit.fit(plain, valves, ArmParams(), actuation_onset=None, **kw)
    assert r.structure["actuation_onset"]["why"].startswith("not tried: no settled hold")
    default = modelfit.fit(rec, valves, ArmParams(), **kw)  # not chosen from the data unless asked
    assert default.fitted.elongation_onset_pa == 0.0
    assert default.structure["actuation_onset"]["why"].startswith("not tried (the default")
    assert r.fitted.elongation_onset_pa == 0.0


#: an arm with a Bouc-Wen loop the default model lacks, a 2x faster elongation mode and pea line
HYSTERETIC = {
    "hysteresis_pressure_pa": 300.0,
    "elongation_natural_frequency_rad_s": 14.0,
    "pea_gas_time_constant_s": 0.075,
}


def _pid_trial(tmp_path, name, arm: dict):
    """One PID-only trial to a target the excitation never held, on ``arm``:
    the true tip (n, 3) from trajectory.csv."""
    import csv
    import json

    from .conftest import run_module

    out = tmp_path / name
    p = run_module(
        "softarm_drake.simulate", "--scenario", "pid_only", "--scenario-text", json.dumps({"arm": arm}),
        "--trials", "1", "--target", "0.05", "-0.08", "0.70", "--out", out, "--quiet",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    with open(out / "trajectory.csv") as f:
        return np.array([[float(r[f"true_{a}_m"]) for a in "xyz"] for r in csv.DictReader(f)])


@pytest.mark.slow
def test_a_hysteretic_arm_gets_its_hysteresis_without_being_asked(tmp_path):
    """Default options on a hysteretic arm: both structures are fitted, the
    hysteresis is kept because the held-out error says so (to the camera's
    noise), and the fitted model predicts a new closed-loop PID trial on
    that arm to within 2 mm RMSE."""
    real = dc.replace(ArmParams(), **HYSTERETIC)
    rec, valves = _record(real, seed=5)
    r = modelfit.fit(rec, valves, ArmParams())
    cands = {c["structure"]: c for c in r.structure["candidates"]}
    assert r.structure["kept"] == "hysteresis", r.structure["why"]
    assert max(cands["no hysteresis"]["holdout_rmse_m"]) > 2e-3  # without it: millimetres off
    assert max(r.rmse_after_m) <= 1e-3, r.rmse_after_m
    assert r.fitted.hysteresis_pressure_pa == pytest.approx(300.0, rel=0.1)
    assert r.verdict["verdict"] == "within noise"
    # behind its datasheet's valves the profiles keep the values the lags were fitted beside:
    # one profile and one lag fit, settled
    assert r.valve_report["rounds"] == 1 and r.valve_report["profiles_settled"], r.valve_report
    fitted = {k: v for k, v in dc.asdict(r.fitted).items()}
    true_tip = _pid_trial(tmp_path, "real", dc.asdict(real))
    predicted = _pid_trial(tmp_path, "fitted", fitted)
    rmse = np.sqrt(np.mean((predicted - true_tip) ** 2, axis=0))
    assert np.all(rmse <= 2e-3), rmse


@pytest.mark.slow
def test_bending_modes_whose_inertia_grows_with_length_get_the_mode_scaling():
    """An arm whose bending inertia and damping grow as the cube of its
    length (the model's modes are otherwise of constant inertia): with
    default options the constant-inertia model stays above the camera's
    noise on the held-out part, so the mode scaling is tried, kept because
    the held-out error says so, fitted close to the arm's exponent, and the
    model is within the noise without a learnt correction."""
    real = dc.replace(ArmParams(), bending_inertia_length_exponent=3.0, bending_damping_ratio=0.2)
    rec, valves = _record(real, seed=3)
    r = modelfit.fit(rec, valves, ArmParams(), valves_from_data=False)
    cands = {c["structure"]: c for c in r.structure["candidates"]}
    assert max(cands["no hysteresis"]["holdout_rmse_m"]) > 1e-3, cands  # constant inertia: beyond the noise
    assert r.structure["mode_scaling"]["kept"], r.structure["mode_scaling"]["why"]
    assert "bending_inertia_length_exponent" in r.names
    assert r.fitted.bending_inertia_length_exponent == pytest.approx(3.0, abs=0.3)
    assert max(r.rmse_after_m) <= 1e-3, r.rmse_after_m
    assert not r.structure["correction"]["kept"] and r.verdict["verdict"] == "within noise"


def test_the_length_exponent_scales_the_bending_inertia_and_damping_and_is_fitted_as_an_offset():
    """At mid stroke the modes are the constant-inertia model's; at length
    l the bending acceleration (a force over an inertia, both terms of the
    force that are not damping unchanged) is divided by (l / l_mid) ** n,
    the damping force grows with it; the exponent is fitted as an offset
    (it may be 0) within the model's range."""
    base, scaled = (
        derive_model(ArmParams()),
        derive_model(dc.replace(ArmParams(), bending_inertia_length_exponent=2.0)),
    )
    for e, rate in ((scaled.l_mid - scaled.l_fold, 0.0), (0.15, 0.0), (0.05, 0.4)):
        x = np.zeros(dynamics.NX)
        x[0], x[1], x[4], x[8] = e, 0.1, rate, 8e3
        a0, a2 = (
            dynamics.derivatives(base, x, x[dynamics.P])[4],
            dynamics.derivatives(scaled, x, x[dynamics.P])[4],
        )
        ratio = ((scaled.l_fold + e) / scaled.l_mid) ** 2
        if rate == 0.0:
            assert a2 == pytest.approx(a0 / ratio, rel=1e-9)
        else:  # the damping force scales with the inertia: the acceleration's damping part is unchanged
            x0 = x.copy()
            x0[4] = 0.0
            d0 = a0 - dynamics.derivatives(base, x0, x0[dynamics.P])[4]
            d2 = a2 - dynamics.derivatives(scaled, x0, x0[dynamics.P])[4]
            assert d2 == pytest.approx(d0, rel=1e-9) and d0 < 0
    lo, hi = modelfit._bounds(["bending_inertia_length_exponent"], ArmParams())
    assert (lo[0], hi[0]) == modelfit.ADDITIVE["bending_inertia_length_exponent"]
    fitted = modelfit._with(ArmParams(), ["bending_inertia_length_exponent"], [2.0], ArmParams())
    assert fitted.bending_inertia_length_exponent == 2.0
    with pytest.raises(ValueError, match="bending_inertia_length_exponent"):
        derive_model(dc.replace(ArmParams(), bending_inertia_length_exponent=9.0))
    with pytest.raises(InputError, match="--mode-scaling"):
        modelfit.check_names(("bending_inertia_length_exponent",), ())
    for name in modelfit.ELASTICITY_PARAMETERS:  # the nonlinear elasticity is a part too
        with pytest.raises(InputError, match="--nonlinear-elasticity"):
            modelfit.check_names((name,), ())
        lo, hi = modelfit._bounds([name], ArmParams())  # from the linear, unstiffened arm up
        assert getattr(ArmParams(), name) + lo[0] == modelfit.ADDITIVE[name][0]


def unfollowable_record(real: ArmParams):
    """(record, the valves) of ``real`` whose bend angle grows with its
    extension (θ × l / 0.4 m), a static map the reduced model's physics
    cannot follow."""
    from softarm_drake.arm import kinematics

    valves = ValveParams()
    d = excitation.design(LIMITS, dt=0.05)
    n_sub = openloop.steps_per_row(0.05, 0.025)
    delivered = openloop.valve_outputs(valves, d.commands, 0.05, n_sub)
    m = derive_model(real)
    x = openloop.states([m], delivered, 0.05, n_sub, len(d.t))[0]
    l = m.l_fold + x[:, 0]
    tip = kinematics.tip_from_config(l, x[:, 1:3] * (l / 0.4)[:, None])
    rng = np.random.default_rng(7)
    meas = tip + rng.normal(0, 0.5e-3, tip.shape)
    meas[np.arange(len(d.t)) % 4 != 0] = np.nan
    chamber = x[:, dynamics.P] + rng.normal(0, 100, (len(d.t), 5))
    return modelfit.Record(d.t, d.commands, meas, chamber), valves


@pytest.mark.slow
def test_a_static_map_the_physics_cannot_follow_gets_a_learnt_correction():
    """An arm whose bend angle grows with its extension (θ × l / 0.4 m): the
    reduced model's physics cannot produce that (its gravity moment only
    lowers a longer arm's bend), so its held-out error stays centimetres off;
    with default options the fit learns a correction on top of it, keeps it
    because the held-out error says so, and calls the model ``corrected`` at
    the camera's noise. The physics refitted around the correction stays the
    arm's (within 6 % where determined: the excitation's diagonal holds reach
    bends where the correction's polynomial follows θ l / 0.4 less exactly,
    and the full length gives 5.2 % of its value to the difference)."""
    real = ArmParams()
    rec, valves = unfollowable_record(real)
    r = modelfit.fit(rec, valves, ArmParams())
    cands = {c["structure"]: c for c in r.structure["candidates"]}
    assert max(cands["no hysteresis"]["holdout_rmse_m"]) > 5e-3  # the physics alone: centimetres off
    assert r.structure["correction"]["kept"], r.structure["correction"]["why"]
    assert max(r.rmse_after_m) <= 1e-3, r.rmse_after_m
    assert r.verdict["verdict"] == "corrected" and r.verdict["physical_worst_axis_rmse_m"] > 5e-3
    for name in ("full_length_m", "elongation_natural_frequency_rad_s", "bending_natural_frequency_rad_s"):
        if name not in r.undetermined:
            assert getattr(r.fitted, name) == pytest.approx(getattr(real, name), rel=0.06), name


@pytest.mark.slow
def test_each_valves_dead_zone_lags_and_dac_come_from_the_record():
    """Five regulators that differ from the datasheet and from each other
    (dead zones 0.5-4.5 kPa, filling 20-150 ms, exhausting up to 3x slower,
    one on an 8-bit DAC): fitted with default options from the datasheet's
    valves, the held-out error falls from millimetres to the camera's noise;
    every dead zone behind a 12-bit DAC is determined and comes back within
    the staircase's 500 Pa, the pea's too, under the staircase's first level
    (seen only in the pea ramp from empty, and profiled again behind the
    lags refitted with it: behind the lags fitted beside the datasheet's
    4 kPa it came out 0.75 kPa, its interval missing it); the 8-bit DAC is
    found, and its channel's dead zone, between levels 3.5 kPa apart, is
    reported undetermined with an interval that holds it; every filling and exhausting
    lag comes back within 15 % (fitted beside the chambers' own gas lags and
    volume couplings, which act in series with them), but for the pea valve's
    30 ms filling, behind a chamber some 30 times slower whose volume coupling
    lengthens its fill too: within 20 %."""
    from softarm_drake.valves.proportional import ValveChannel

    channels = {
        "pea": ValveChannel(dead_zone_pa=500.0, time_constant_s=0.03, exhaust_time_constant_s=0.08),
        "b1": ValveChannel(dead_zone_pa=3500.0, time_constant_s=0.05, exhaust_time_constant_s=0.15),
        "b2": ValveChannel(dead_zone_pa=2500.0, time_constant_s=0.02, exhaust_time_constant_s=0.06),
        "b3": ValveChannel(dead_zone_pa=4500.0, time_constant_s=0.15),
        "b4": ValveChannel(dead_zone_pa=4000.0, time_constant_s=0.1, exhaust_time_constant_s=0.3, dac_bits=8),
    }
    real = dc.replace(ArmParams(), full_length_m=0.47, elongation_preload_pa=6000.0)
    rec, valves = _record(real, seed=3, real_valves=ValveParams(channels=channels))
    datasheet = modelfit.fit(rec, valves, ArmParams(), valves_from_data=False, learnt_correction=False)
    assert max(datasheet.rmse_after_m) > 2e-3, datasheet.rmse_after_m  # the datasheet's valves: mm off
    r = modelfit.fit(rec, valves, ArmParams())
    assert max(r.rmse_after_m) <= 1e-3, r.rmse_after_m
    assert r.verdict["verdict"] == "within noise"
    found = r.valve_report["channels"]
    for ch, truth in channels.items():
        dz = found[ch]["dead_zone_pa"]
        if ch == "b4":  # 8 bits over 900 kPa: a count is 3.5 kPa
            assert not dz["determined"] and dz["interval"][0] <= truth.dead_zone_pa <= dz["interval"][1], dz
        else:
            assert dz["determined"] and abs(dz["fitted"] - truth.dead_zone_pa) <= 500.0, (ch, dz)
        exhaust = truth.exhaust_time_constant_s or truth.time_constant_s
        assert found[ch]["exhaust_time_constant_s"]["fitted"] == pytest.approx(exhaust, rel=0.15), ch
        fill = 0.2 if ch == "pea" else 0.15
        assert found[ch]["time_constant_s"]["fitted"] == pytest.approx(truth.time_constant_s, rel=fill), ch
    assert found["b4"]["dac_bits"]["fitted"] == 8
    assert [found[ch]["dac_bits"]["fitted"] for ch in ("pea", "b1", "b2", "b3")] == [12] * 4
    assert r.valve_report["rounds"] >= 2  # the profiles again, behind the lags refitted with them
    # the valve lags' fit starts where it cannot end above its nested null (the gas lags alone)
    assert r.valve_report["lags"]["likelihood_ratio"] >= 0 and r.valve_report["lags"]["kept"] == "fitted"
    assert r.valves.channels["b4"].dac_bits == 8  # and the fitted valves are what the result carries


def test_the_step_check_finds_the_modes_rk4_cannot_follow_like_the_steps_themselves():
    """The fit's step check (RK4's amplification at the model's eigenvalues)
    against the real RK4 step of the dynamics: a small disturbance of a pose
    held by a model with a stiff bending mode grows per step by the factor
    the check reports (power iteration over 40 steps), the datasheet arm's
    modes are followed, and a smaller step follows the stiff ones too."""
    stiff = derive_model(dc.replace(ArmParams(), bending_natural_frequency_rad_s=110.0))
    x0 = dynamics.equilibrium_state(stiff, np.array([12e3, 0.0, 8e3, 0.0, 0.0]))
    h = 0.025
    report = modelfit.step_stability(stiff, x0[None], h)
    assert not report["stable"] and report["max_rk4_amplification"] > 1.05
    d = np.zeros(dynamics.NX)
    d[4] = 1.0  # a bending rate; renormalised every step, so it stays a small disturbance
    growth = []
    for _ in range(40):
        x = dynamics.step(stiff, x0 + 1e-7 * d, x0[dynamics.P], h)
        d = (x - dynamics.step(stiff, x0, x0[dynamics.P], h)) / 1e-7
        growth.append(np.linalg.norm(d))
        d /= growth[-1]
    assert np.mean(growth[-10:]) == pytest.approx(report["max_rk4_amplification"], rel=0.1)
    assert modelfit.step_stability(stiff, x0[None], 0.002)["stable"]
    datasheet = derive_model(ArmParams())
    held = dynamics.equilibrium_state(datasheet, np.array([[4e3, 0, 0, 0, 0], [20e3, 0, 20e3, 0, 0]]))
    assert modelfit.step_stability(datasheet, held, h)["stable"]
    assert modelfit.step_stability(stiff, np.full((3, dynamics.NX), np.nan), h)["why"] == "the model diverges"


def _hold_problem(*, chamber: bool = False):
    """A 20 s record of two holds (pea alone, then a bellows too) as an estimation problem."""
    t = np.arange(0.0, 20.0, 0.05)
    commands = np.zeros((len(t), 5))
    commands[:, 0] = 12e3
    commands[t >= 10.0, 2] = 8e3
    valves = ValveParams()
    tip = np.zeros((len(t), 3))
    rec = modelfit.Record(
        t=t, commands=commands, tip=tip, chamber=target_pressure(valves, commands) if chamber else None
    )
    return modelfit.Problem(
        rec, valves, ArmParams(), max_step_s=0.025, tip_sigma_m=0.5e-3, pressure_sigma_pa=200.0,
        rows=slice(0, len(t)), skip_s=0.0,
    )  # fmt: skip


def test_a_trial_model_the_stations_step_cannot_integrate_gets_no_finite_residuals():
    """The fit's wall: a model whose bending mode RK4's 25 ms step amplifies
    at the record's settled holds is not integrable there, and its residuals
    are non-finite (the optimiser then shortens its step instead of
    ending on it); the datasheet arm's are finite."""
    problem = _hold_problem()
    assert len(problem.hold_ends) == 2  # one pose per settled hold
    stiff = dc.replace(ArmParams(), bending_natural_frequency_rad_s=110.0)
    (m_ok, m_stiff), (x_ok, x_stiff) = problem.states([ArmParams(), stiff])
    assert problem.integrable(m_ok, x_ok) and not problem.integrable(m_stiff, x_stiff)
    tip = dynamics.tip_position(m_ok, x_ok)
    assert np.all(np.isfinite(problem.residuals_of_states(m_ok, x_ok, tip)))
    assert not np.any(np.isfinite(problem.residuals_of_states(m_stiff, x_stiff, tip)))


def test_a_model_that_chatters_at_the_fold_is_a_wall_even_where_the_records_holds_never_rest():
    """A fast elongation mode (30 rad/s at mid stroke) is followed by the 25 ms
    step at every hold of a record whose PEAs stay unfolded (12 kPa), but at
    the fold its stiffness is several times higher and RK4 chatters there
    (the vented arm: the pea chamber swings by kPa each step instead of
    decaying): the fold's poses are checked too, so the fit walls it off and
    the exported model's step check reports it."""
    problem = _hold_problem(chamber=True)
    fast = dc.replace(ArmParams(), elongation_natural_frequency_rad_s=30.0, elongation_preload_pa=5300.0)
    (m_ok, m_fast), (x_ok, x_fast) = problem.states([ArmParams(), fast])
    h = problem.h
    holds = x_fast[problem.hold_ends]
    assert modelfit.step_stability(m_fast, holds, h)["stable"]  # the holds alone pass
    assert not modelfit.step_stability(m_fast, holds, h, also=modelfit.folded_states(m_fast))["stable"]
    assert problem.integrable(m_ok, x_ok) and not problem.integrable(m_fast, x_fast)
    # and it is the real step that chatters: a vented arm at 1 kPa does not decay, it swings
    x = dynamics.equilibrium_state(m_fast, np.array([1e3, 0, 0, 0, 0]))
    swings = []
    for _ in range(20):
        x = dynamics.step(m_fast, x, np.zeros(5), h)
        swings.append(x[6])
    assert min(swings) < -500.0  # a vented chamber far below the atmosphere: numerical, not physical
    x = dynamics.equilibrium_state(m_ok, np.array([1e3, 0, 0, 0, 0]))
    for _ in range(20):
        x = dynamics.step(m_ok, x, np.zeros(5), h)
        assert -1.0 < x[6] < 1e3


def test_a_parameter_set_the_model_rejects_is_a_wall_and_not_a_crash(monkeypatch):
    """Inside their own bounds two parameters can contradict each other (a
    bend offset past a full length that came down towards it), and
    ``derive_model`` rejects the set. A fit's trial there gets non-finite
    residuals (a wall, like a diverging model) instead of a traceback; the
    valid sets beside it simulate exactly as ``Problem.states`` does; a
    dynamics stage started next to the contradiction steps into it, is
    refused, and ends on a valid arm."""
    problem = _hold_problem(chamber=True)
    bad = dc.replace(ArmParams(), full_length_m=0.33, full_bend_offset_m=0.34)
    with pytest.raises(ValueError, match="full_bend_offset_m"):
        derive_model(bad)
    assert modelfit.derived(bad) is None
    (m, x), (none, no_x) = problem.trial_states([ArmParams(), bad])
    (m0,), (x0,) = problem.states([ArmParams()])
    np.testing.assert_array_equal(x, x0)
    assert none is None and no_x is None
    ok = problem.residuals_of_states(m, x, dynamics.tip_position(m, x))
    assert problem.wall().shape == ok.shape and not np.any(np.isfinite(problem.wall()))
    walls = []
    wall = problem.wall
    monkeypatch.setattr(problem, "wall", lambda: walls.append(1) or wall())
    names = ["full_length_m", "full_bend_offset_m"]
    a = ArmParams()
    start = np.log([0.33 / a.full_length_m, 0.32999 / a.full_bend_offset_m])  # a difference step short of it
    r = modelfit._fit_dynamic(problem, a, names, start, max_nfev=30)
    assert walls, "the stage never reached the contradiction: the test proves nothing"
    assert np.isfinite(r.cost) and modelfit.derived(modelfit._with(a, names, r.x, a)) is not None


def test_a_fit_stops_at_a_wall_of_diverging_models_instead_of_crashing():
    """A parameter step whose model diverges (non-finite residuals) in the
    forward-difference Jacobian: the column comes from the backward
    difference, and the fit ends before the wall (it used to crash in
    scipy's SVD on the non-finite Jacobian)."""

    def residual_sets(thetas):  # the data want theta = 1; models beyond 0.5 diverge
        return [
            np.full(4, np.nan) if th[0] > 0.5 else np.r_[th[0] - 1.0, 0.1 * (th[0] - 1.0), 0, 0]
            for th in thetas
        ]

    r = modelfit.solve(residual_sets, np.array([0.5 - 5e-5]), np.array([-1.0]), np.array([2.0]), max_nfev=50)
    assert np.isfinite(r.x[0]) and r.x[0] <= 0.5 and np.all(np.isfinite(r.jac))


def test_a_parameter_at_its_upper_bound_is_differentiated_inside_the_bounds():
    """The data want theta beyond its upper bound (an arm's own limit, past
    which the model rejects the value): the fit ends at the bound and no
    residual is asked for outside it (a forward-difference step there is
    taken backwards; it used to cross the bound, and a volume coupling of
    2.0001 crashed the valve stage). A rejected arm in the valve stage is a
    wall, not a crash."""
    asked = []

    def residual_sets(thetas):
        asked.extend(th[0] for th in thetas)
        return [np.r_[th[0] - 3.0, 0.0] for th in thetas]

    r = modelfit.solve(residual_sets, np.array([0.0]), np.array([-1.0]), np.array([1.0]), max_nfev=50)
    assert r.x[0] == pytest.approx(1.0, abs=1e-6) and max(asked) <= 1.0
    real = ArmParams()
    rec, valves = _record(real)
    problem = modelfit.Problem(
        rec, valves, real, max_step_s=0.025, tip_sigma_m=5e-4, pressure_sigma_pa=200.0, rows=slice(0, 2000)
    )
    good, wall = modelfit._valve_residuals(problem, [(derive_model(real), valves), (None, valves)])
    assert np.all(np.isfinite(good)) and good.shape == wall.shape and np.all(np.isnan(wall))


def test_pressure_readings_weigh_no_more_than_their_sensor_is_worth_where_the_model_misses_the_tip():
    """Noise-free pressure readings that the model follows (a residual far
    below the sensor's nominal σ): while the model follows the tip to the
    camera's noise they keep the weight of their own scatter (floored at 5 %
    of the nominal: they pin what the tip sees poorly); where it misses the
    tip by more than twice the camera's σ they weigh as their nominal σ,
    the sensor's accuracy, and cannot outweigh the tip. The tip's σ
    follows its scatter either way."""
    problem = _hold_problem(chamber=True)
    n_tip = int(problem.tip_rows[: problem.n_rows].sum()) * 3
    n_p = int(problem.p_rows[: problem.n_rows].sum()) * 5
    rng = np.random.default_rng(0)
    p = rng.normal(0, 1e-3, n_p)  # residuals in units of the nominal σ
    tip_sigma, p_sigma = problem.noise_levels(np.r_[rng.normal(0, 5.0, n_tip), p])
    assert tip_sigma == pytest.approx(5.0 * 0.5e-3, rel=0.1)
    assert p_sigma == 200.0
    tip_sigma, p_sigma = problem.noise_levels(np.r_[rng.normal(0, 1.0, n_tip), p])
    assert tip_sigma == pytest.approx(0.5e-3, rel=0.1)
    assert p_sigma == pytest.approx(0.05 * 200.0)


def test_a_part_that_pays_only_beside_another_is_kept_with_it():
    """The structure climb: neither refinement earns its place alone (the
    correction's fit did not converge, which the report says), but both
    together lower the held-out error by more than the rule asks: both are
    kept; a two-part step that does not earn it is not."""
    from types import SimpleNamespace

    def cand(mm, converged=True):
        return SimpleNamespace(
            rmse_after_m=[mm * 1e-3] * 3, converged=converged, noise={"tip_m": 0.5e-3},
            stages=[{"message": "The maximum number of function evaluations is exceeded."}],
        )  # fmt: skip

    S, C = modelfit.SCALING, modelfit.CORRECTION
    cands = {frozenset(): cand(30), frozenset({S}): cand(29.5), frozenset({C}): cand(18, converged=False)}
    why = {}
    assert (
        modelfit._select({**cands, frozenset({S, C}): cand(10)}, {S: None, C: None}, why)
        is not cands[frozenset()]
    )
    assert "mode scaling + learnt correction lowers" in why[S] and why[S] == why[C]
    why = {}
    kept = modelfit._select({**cands, frozenset({S, C}): cand(28)}, {S: None, C: None}, why)
    assert kept is cands[frozenset()]
    assert "did not converge" in why[C] and "does not earn" in why[S]


def test_a_records_tip_noise_is_measured_from_its_settled_holds_without_a_model():
    """The camera's σ from the frames of the settled holds alone: 0.7 mm of
    noise on holds that creep by 2 mm each (a drift no neighbour difference
    sees) comes back within 10 %, whatever the poses; frames in the first
    seconds of a hold (the arm still moving) do not count; a record
    without enough settled frames gives None."""
    rng = np.random.default_rng(3)
    dt, hold = 0.05, int(8.0 / 0.05)
    n = 30 * hold
    t = np.arange(n) * dt
    commands = np.repeat(rng.uniform(0, 20e3, (30, 5)), hold, axis=0)
    since = (np.arange(n) % hold) * dt
    poses = np.repeat(rng.uniform(-0.2, 0.2, (30, 3)), hold, axis=0) + [0, 0, 0.8]
    swing = 0.05 * np.exp(-since / 0.5)[:, None] * np.cos(12 * since)[:, None]  # the move into each hold
    tip = poses + swing + 2e-3 * (since / 8.0)[:, None] + rng.normal(0, 0.7e-3, (n, 3))
    tip[np.arange(n) % 4 != 0] = np.nan  # a frame every 0.2 s
    sigma = modelfit.record_tip_noise(modelfit.Record(t=t, commands=commands, tip=tip))
    assert sigma == pytest.approx(0.7e-3, rel=0.1)
    short = modelfit.Record(t=t[:hold], commands=commands[:hold], tip=tip[:hold])
    assert modelfit.record_tip_noise(short) is None  # one hold: 23 triples, fewer than MIN_NOISE_FRAMES


def test_a_richer_structure_is_judged_against_the_cameras_noise_not_the_models_error():
    """On a model millimetres off (the Cosserat rod) the fit's residual
    scale is its own error, 5 mm, and asking a part to gain 0.2 of that
    refused a nonlinear elasticity that took the held-out RMSE from 4.21
    to 3.44 mm (18 %); weighed against the noise the record's settled holds
    show (0.52 mm) it earns its place. Without a measured noise the
    residual scale stays the yardstick, and a gain within both yardsticks is
    still refused."""
    from types import SimpleNamespace

    def cand(mm, measured):
        return SimpleNamespace(
            rmse_after_m=[mm * 1e-3] * 3, converged=True,
            noise={"tip_m": 5.0e-3, "tip_measured_m": measured}, stages=[{"message": ""}],
        )  # fmt: skip

    simple, richer = cand(4.21, 0.52e-3), cand(3.44, 0.52e-3)
    assert modelfit.selection_sigma(simple) == 0.52e-3
    kept, why = modelfit.select_structure(simple, richer, "nonlinear elasticity")
    assert kept is richer and why["kept"] == "nonlinear elasticity", why
    kept, why = modelfit.select_structure(cand(4.21, None), cand(3.44, None), "nonlinear elasticity")
    assert kept is not richer and "1.00 mm" in why["why"], why  # 0.2 x 5 mm: the old yardstick
    kept, _ = modelfit.select_structure(simple, cand(4.15, 0.52e-3), "nonlinear elasticity")
    assert kept is simple  # 1.4 %: no part earns its place on that
    # a noisy camera's own scatter is larger than a good model's residual scale: the smaller counts
    assert (
        modelfit.selection_sigma(SimpleNamespace(noise={"tip_m": 0.5e-3, "tip_measured_m": 0.9e-3})) == 0.5e-3
    )


@pytest.mark.slow
def test_an_arm_with_a_power_law_spring_and_pressure_stiffening_gets_the_nonlinear_elasticity():
    """An arm whose PEA spring is a power law past the fold (exponent 2)
    and whose bellows stiffen the PBA as they fill (200 % per rated pressure): with default options the
    model without the nonlinear elasticity stays above the camera's noise on
    the held-out part, so the part is tried, kept because the held-out error
    says so, its exponent and stiffening found, and the model is within the
    noise without a learnt correction."""
    real = dc.replace(ArmParams(), elongation_spring_exponent=2.0, bending_pressure_stiffening=2.0)
    rec, valves = _record(real, seed=4)
    r = modelfit.fit(rec, valves, ArmParams(), valves_from_data=False)
    cands = {c["structure"]: c for c in r.structure["candidates"]}
    assert max(cands["no hysteresis"]["holdout_rmse_m"]) > 1e-3, cands  # a linear spring: beyond the noise
    assert r.structure["nonlinear_elasticity"]["kept"], r.structure["nonlinear_elasticity"]["why"]
    assert set(modelfit.ELASTICITY_PARAMETERS) <= set(r.names)
    assert r.fitted.elongation_spring_exponent == pytest.approx(2.0, abs=0.05)
    assert r.fitted.bending_pressure_stiffening == pytest.approx(2.0, abs=0.3)
    assert max(r.rmse_after_m) <= 1e-3, r.rmse_after_m
    assert not r.structure["correction"]["kept"] and r.verdict["verdict"] == "within noise"
    assert not r.structure["mode_scaling"]["kept"]  # the part the arm has, not one that came along


def test_a_model_millimetres_off_is_never_at_the_noise_floor_its_own_residuals_inflate():
    """The shortcut that skips the richer structures ("the held-out error is at
    the record's noise") holds only for a model the verdict calls within the
    noise: a hysteretic arm fitted without its loop misses every hold by
    millimetres, and the record's σ, the robust scale of that fit's own
    residuals, came out 3.40 mm beside its 3.39 mm held-out error (its
    hysteresis then went untried); a model at the camera's 0.5 mm is."""
    from types import SimpleNamespace

    off = SimpleNamespace(rmse_after_m=[1.97e-3, 1.85e-3, 5.18e-3], noise={"tip_m": 3.40e-3})
    assert modelfit.holdout_norm(off.rmse_after_m) <= off.noise["tip_m"] / (1 - modelfit.KEEP_FRACTION)
    assert not modelfit.at_noise_floor(off, modelfit.TIP_SIGMA_M)
    good = SimpleNamespace(rmse_after_m=[0.50e-3, 0.48e-3, 0.47e-3], noise={"tip_m": 0.49e-3})
    assert modelfit.at_noise_floor(good, modelfit.TIP_SIGMA_M)


def test_the_held_out_breakdown_puts_an_error_made_in_fast_swings_in_the_fast_band():
    """A model that is exact at rest and 10 mm off only in the middle of its
    0.6 m/s swings: the breakdown's ends of holds are exact, the fast
    band carries the whole mean square, and the held-out part's rows are
    the only ones counted."""
    dt = 0.05
    t = np.arange(0, 40, dt)
    # holds of 2 s joined by 0.5 s swings of 0.3 m (0.6 m/s), alternating sides
    level = np.zeros_like(t)
    commands = np.zeros((len(t), 5))
    for k, t0 in enumerate(np.arange(0, 40, 2.5)):
        side = 0.15 if k % 2 else -0.15
        rows = t >= t0
        level[rows] = side
        commands[rows, 1] = 1e4 if k % 2 else 0.0
        commands[rows, 3] = 0.0 if k % 2 else 1e4
    sim = np.zeros((len(t), 3))
    sim[:, 0] = np.convolve(level, np.ones(10) / 10, mode="full")[: len(t)]  # 0.5 s ramps between holds
    sim[:, 2] = 0.6
    speed = np.linalg.norm(np.gradient(sim, t, axis=0), axis=1)
    measured = sim.copy()
    measured[speed > 0.45, 0] += 0.01  # inside the swings, not at their first and last rows
    measured[1::4] = np.nan  # frames missing here and there
    rec = modelfit.Record(t=t, commands=commands, tip=measured)
    split = len(t) // 2
    b = modelfit.holdout_breakdown(rec, sim, split)
    ends = b["hold_ends"]
    assert ends["rows"] >= 6 and max(ends["rmse_m"]) == 0.0  # one frame at the end of each held-out hold
    slow, mid, fast = b["by_model_tip_speed"]
    assert fast["speed_m_s"] == [0.3, None] and fast["share_of_mean_square"] == pytest.approx(1.0)
    assert 0.005 < fast["rmse_m"][0] <= 0.01 and fast["rmse_m"][1] == 0.0
    assert slow["share_of_mean_square"] == 0.0 and mid["share_of_mean_square"] == 0.0
    seen = np.all(np.isfinite(measured), axis=1)
    assert slow["rows"] + mid["rows"] + fast["rows"] == seen[split:].sum()


def test_the_settled_hold_a_model_misses_most_is_named_with_its_command():
    """A model exact at every settled hold but one, which it misses by 10 mm
    in z: that hold comes first among the worst, with its time and command;
    a hold shorter than the settling time, the holds of the start-up section
    and the held-out part are not judged (a larger miss there is not
    listed); frames lost on the way change nothing."""
    dt = 0.05
    t = np.arange(0, 60, dt)
    commands = np.zeros((len(t), 5))
    for k, t0 in enumerate(np.arange(0, 60, 4.0)):  # 4 s holds at stepped pea levels
        commands[t >= t0, 0] = 2000.0 * (k + 1)
    commands[(t >= 20.0) & (t < 21.0), 1] = 5000.0  # a 1 s hold: never settled
    sim = np.zeros((len(t), 3))
    sim[:, 2] = 0.6 + commands[:, 0] * 1e-5
    measured = sim.copy()
    missed = (t >= 8.0) & (t < 12.0)  # the hold of 6 kPa, from 8 to 12 s
    measured[missed, 2] -= 0.01
    measured[(t >= 20.0) & (t < 21.0), 2] -= 0.05  # the short hold, missed by more
    split = int(np.searchsorted(t, 40.0))
    measured[split:, 2] += 0.03  # the held-out part, missed by more still
    measured[2::7] = np.nan
    rec = modelfit.Record(t=t, commands=commands, tip=measured)
    h = modelfit.settled_hold_errors(rec, sim, split)
    first = h["worst"][0]
    assert first["error_norm_m"] == pytest.approx(0.01) and first["error_m"][2] == pytest.approx(0.01)
    assert 11.0 <= first["t_s"] < 12.0 and first["command_pa"] == [6000.0, 0.0, 0.0, 0.0, 0.0]
    assert [w["error_norm_m"] for w in h["worst"][1:]] == [0.0, 0.0]
    # the ten 4 s holds before 40 s, less the two that end in the start-up section (its
    # first 10 s) and the one the 1 s hold cuts in two (1 s, then 3 s whose last frame
    # comes less than 3 s after its start)
    assert h["holds"] == 7
    assert h["median_error_m"] == 0.0 and h["rmse_m"][2] == pytest.approx(0.01 / np.sqrt(7))
    from softarm_drake.fit_arm import settled_hold_warnings, settled_holds_line

    line = settled_holds_line(h)
    assert "worst 10.0 mm at" in line and "(pea 6.0 kPa)" in line
    # a hold missed far beyond the others (and beyond 10 camera σ) is warned about, by name
    (warning,) = settled_hold_warnings(h, 0.5e-3)
    assert "10.0 mm at 12.0 s" in warning and "(pea 6.0 kPa)" in warning and "--fit-also" in warning
    # an extension's hold, the bellows vented: the actuation onset and the fold's softness as well
    assert "--actuation-onset-auto" in warning
    assert "elongation_preload_softness_m" in warning
    assert settled_hold_warnings(h, 1.5e-3) == []  # 10 mm is within 10 σ of a 1.5 mm camera
    bent = commands.copy()
    bent[(t >= 8.0) & (t < 12.0), 2] = 8000.0  # the same miss at a hold with a bellows full
    h_bent = modelfit.settled_hold_errors(modelfit.Record(t=t, commands=bent, tip=measured), sim, split)
    (warning,) = settled_hold_warnings(h_bent, 0.5e-3)
    assert "b2 8.0 kPa" in warning and "rest_length_m" in warning and "softness" not in warning
    measured[missed, 2] += 0.006  # missed by 4 mm only: under 10 σ of the 0.5 mm camera
    h = modelfit.settled_hold_errors(modelfit.Record(t=t, commands=commands, tip=measured), sim, split)
    assert h["worst"][0]["error_norm_m"] == pytest.approx(0.004) and settled_hold_warnings(h, 0.5e-3) == []


def test_a_parameter_stopped_by_its_search_range_is_reported_at_that_end():
    """A log-ratio parameter at 0.2x its initial value (the search range's
    end: a warning) and an offset parameter at the top of its physical
    range (the physics' own limit: an answer) are at the ends of their
    ranges; one well inside is not; within 1 % of the range's width counts
    as at the end."""
    initial = ArmParams()
    names = [
        "bending_hardening_fraction",
        "bending_inertia_length_exponent",
        "full_length_m",
        "bending_gravity_moment_pa",
    ]
    top = modelfit.ADDITIVE["bending_inertia_length_exponent"][1]
    fitted = dc.replace(
        initial,
        bending_hardening_fraction=0.2 * initial.bending_hardening_fraction * (1 + 1e-9),
        bending_inertia_length_exponent=top - 1e-6,
        full_length_m=initial.full_length_m * 1.02,
        bending_gravity_moment_pa=initial.bending_gravity_moment_pa * 5.0 * np.exp(-0.005 * np.log(25.0)),
    )
    ends = modelfit.ended_at_bounds(names, initial, fitted)
    assert ends["bending_hardening_fraction"]["side"] == "lower"
    assert ends["bending_hardening_fraction"]["bound"] == pytest.approx(
        0.2 * initial.bending_hardening_fraction
    )
    assert ends["bending_inertia_length_exponent"] == {
        "side": "upper", "bound": pytest.approx(top), "kind": "physical limit"
    }  # fmt: skip
    assert ends["bending_hardening_fraction"]["kind"] == "search range"
    assert ends["bending_gravity_moment_pa"]["side"] == "upper"  # half a per cent of the range short of it
    assert "full_length_m" not in ends
    assert modelfit.ended_at_bounds(names, initial, initial) == {}


@pytest.mark.slow
def test_a_correction_refit_that_frees_a_part_reports_every_parameter_it_fitted():
    """The learnt correction's refit with a physical part freed beside it
    (how the richest candidate is fitted): the result names the freed
    parameters with their standard errors, so the report's table holds
    every parameter of the kept model, not only the physical fit's."""
    real = dc.replace(ArmParams(), bending_pressure_stiffening=1.0)
    rec, valves = _record(real, seed=5)
    physical = modelfit.fit_one(rec, valves, ArmParams(), max_nfev=40)
    assert not set(modelfit.ELASTICITY_PARAMETERS) & set(physical.names)
    r = modelfit.fit_correction(physical, also=modelfit.ELASTICITY_PARAMETERS, max_nfev=40)
    assert set(modelfit.ELASTICITY_PARAMETERS) <= set(r.names)
    assert set(r.standard_error) == set(r.names)
    assert r.fitted.bending_pressure_stiffening > 0.3  # freed and fitted towards the arm's
    assert set(r.undetermined) <= set(r.names)


def test_a_correction_refit_whose_trial_diverges_meets_a_wall_not_a_crash(monkeypatch):
    """A trial of the correction's refit that diverges (its tip non-finite on
    every row: seen on a camera-only record of the Cosserat rod, whose fit
    crashed with numpy's "zero-size array" from the correction's solve) is a
    wall to the optimiser, as in every other stage: the refit goes on and
    ends on a finite model and correction."""
    rec, valves = _record(ArmParams(), seed=3)
    rec = dc.replace(rec, chamber=None)  # a camera-only record, as the crash was found on
    physical = modelfit.fit_one(rec, valves, ArmParams(), max_nfev=5)
    problem = physical.problem
    real = problem.trial_states
    calls = []

    def diverging_steps(param_sets):
        out = real(param_sets)
        calls.append(len(param_sets))
        if len(param_sets) > 1 and calls.count(len(param_sets)) == 1:  # the first Jacobian's steps diverge
            return out[:1] + [(m, np.full_like(x, np.nan)) for m, x in out[1:]]
        return out

    monkeypatch.setattr(problem, "trial_states", diverging_steps)
    r = modelfit.fit_correction(physical, max_nfev=10)
    assert len(calls) > 2  # the optimiser went on past the wall
    assert np.all(np.isfinite(r.simulated_tip[1][problem.tip_rows]))
    assert np.all(np.isfinite(r.fitted.tip_correction.radial_m + r.fitted.tip_correction.axial_m))


def test_a_start_too_stiff_for_the_step_is_slowed_until_the_step_holds_it():
    """A statics stage can leave the arm's elongation mode stiffer than the
    station's 25 ms step holds (the fit's wall: every start would be refused
    and the fit could not start); the dynamics stages' start is that arm
    with its free mode frequencies slowed until the step holds it; a held
    frequency is never touched, and an integrable arm is left as it is."""
    problem = _hold_problem()
    stiff = dc.replace(ArmParams(), elongation_natural_frequency_rad_s=30.0)  # the wall: near 17 rad/s here
    ((m, x),) = problem.trial_states([stiff])
    assert not problem.integrable(m, x)
    start, f = modelfit.integrable_start(problem, stiff, modelfit.DYNAMIC_PARAMETERS)
    assert f < 1.0 and f == pytest.approx(
        modelfit.SLOWER_START ** round(np.log(f) / np.log(modelfit.SLOWER_START))
    )
    ((m, x),) = problem.trial_states([start])
    assert problem.integrable(m, x)
    assert start.elongation_natural_frequency_rad_s == pytest.approx(30.0 * f)
    assert start.bending_natural_frequency_rad_s == pytest.approx(
        ArmParams().bending_natural_frequency_rad_s * f
    )
    # one step less slow would not do: the first integrable try is taken
    back = dc.replace(
        start, **{n: getattr(start, n) / modelfit.SLOWER_START for n in modelfit.MODE_FREQUENCIES}
    )
    ((m, x),) = problem.trial_states([back])
    assert not problem.integrable(m, x)
    assert modelfit.integrable_start(problem, stiff, ()) == (stiff, 1.0)  # both held: untouched
    assert modelfit.integrable_start(problem, ArmParams(), modelfit.DYNAMIC_PARAMETERS) == (ArmParams(), 1.0)


def test_a_resumed_excitation_settles_then_plays_the_rest_of_the_design_from_a_step():
    """An interrupted experiment resumes from one of the design's step or
    hold starts: its own start-up section (the design's first 10 s), then
    the design's commands from there, its sections shifted to follow; a
    time that is not a start is refused."""
    d = excitation.design(LIMITS, dt=0.05)
    assert d.starts[0] == 0.0 and np.all(np.diff(d.starts) > 0) and d.starts[-1] < d.duration_s
    assert len(d.starts) > 100  # a start at every hold, step and ramp: little is re-run
    from_s = float(d.starts[len(d.starts) // 2])
    r = excitation.resumed(d, from_s, LIMITS)
    settle = int(round(excitation.SETTLE_SECTION_S / 0.05))
    np.testing.assert_array_equal(r.commands[:settle], d.commands[:settle])
    np.testing.assert_array_equal(r.commands[settle:], d.commands[int(round(from_s / 0.05)) :])
    assert r.duration_s == pytest.approx(d.duration_s - from_s + excitation.SETTLE_SECTION_S)
    assert r.sections[0] == ("settle", 0.0, excitation.SETTLE_SECTION_S)
    assert r.sections[-1][0] == "combined" and r.sections[-1][2] == pytest.approx(r.duration_s)
    assert r.starts[1] == pytest.approx(excitation.SETTLE_SECTION_S)
    with pytest.raises(InputError, match="not where a step or hold"):
        excitation.resumed(d, 0.5 * (from_s + d.starts[len(d.starts) // 2 + 1]), LIMITS)


def test_a_joined_record_leaves_each_parts_settle_out_of_the_fit():
    """Two parts of an experiment joined (``experiment.join``): one uniform
    grid, and the second part's settle, like the first's, is in no
    residual of the fit and no settled hold, and counts in no held-out
    figure; rows outside the settles are fitted as before."""
    from softarm_drake.modelfit import experiment

    def part(seconds, level):
        t = np.arange(0.0, seconds, 0.05)
        commands = np.zeros((len(t), 5))
        commands[:, 0] = 12e3
        commands[t >= 15.0, 2] = level
        settle = t < excitation.SETTLE_SECTION_S
        return modelfit.Record(t=t, commands=commands, tip=np.zeros((len(t), 3)), settle=settle)

    first = experiment.cut(part(40.0, 8e3), 30.0)
    joined = experiment.join(first, part(40.0, 4e3))
    np.testing.assert_allclose(np.diff(joined.t), 0.05)
    second = joined.t >= 30.0 - 1e-9
    resettle = second & (joined.t < 30.0 + excitation.SETTLE_SECTION_S - 1e-9)
    assert np.array_equal(joined.settle, (joined.t < excitation.SETTLE_SECTION_S - 1e-9) | resettle)
    p = modelfit.Problem(
        joined, ValveParams(), ArmParams(), max_step_s=0.025, tip_sigma_m=0.5e-3, pressure_sigma_pa=200.0,
        rows=slice(0, len(joined.t)),
    )  # fmt: skip
    assert not p.tip_rows[joined.settle].any() and p.tip_rows[~joined.settle].all()
    assert not modelfit.settled_rows(joined)[resettle].any()
    assert not modelfit.hold_ends(joined)[resettle].any() and modelfit.hold_ends(joined)[second].any()
    sim = np.zeros_like(joined.tip)
    sim[resettle] = 1.0  # a miss in the resumed part's settle only
    assert modelfit.holdout_rmse(joined.tip, sim, 0, modelfit.after_settle(joined)) == [0.0] * 3
    # a part that did not get past its first step after the settle keeps nothing
    d = excitation.design(LIMITS, dt=0.05)
    early = part(excitation.SETTLE_SECTION_S + 0.5, 0.0)
    assert experiment.resume_from(d, early) is None
    late = part(100.0, 0.0)
    late.tip[late.t > 80.0] = np.nan  # the last frame at 80 s: resume at the last start a second before it
    point = experiment.resume_from(d, late)
    assert point == d.starts[d.starts <= 79.0 + 1e-9][-1]
