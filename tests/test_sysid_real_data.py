"""Identification on data this project did not generate (``docs/identification.md``):
the cascaded-tanks benchmark (real laboratory data, two experiments), a separate
validation record, units from the data, ``best`` over every model reported,
the nonlinear state-space model, and ARX / OE against independent fits."""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import optimize, signal

from softarm_drake.identification import nlss, pem
from softarm_drake.identification.data import Record, read_csv, validate_record, write_csv
from softarm_drake.identification.methods import identify, simulate, simulate_from_start
from softarm_drake.identification.plots import display
from softarm_drake.resources import builtin_path

from .conftest import run_module

#: Schoukens, Mattsson, Wigren, Noel (2016), "Cascaded tanks benchmark combining
#: soft and hard nonlinearities" (nonlinearbenchmark.org): u pump voltage (V),
#: y lower tank level (V), Ts 4 s; copied unchanged (tests/data/README.md)
TANKS = Path(__file__).parent / "data" / "cascaded_tanks"
EST, VAL = TANKS / "cascaded_tanks_est.csv", TANKS / "cascaded_tanks_val.csv"


def _models(s):
    return [r for r in s["table"] if r["status"] != "failed"]


def _best_is_best(s):
    """``best`` is at least as good as every model the run reported."""
    fits = [r["fit_percent"] for r in _models(s)]
    for m in s["methods"]:
        if m["status"] != "failed":
            fits.append(m["fit_percent"])
        for c in m.get("order_selection", {}).get("candidates", []):
            if np.isfinite(c["validation_fit_percent"]):
                assert any(r["orders"] == c["orders"] and r["method"] == c["method"] for r in s["table"]), (
                    c
                )  # every candidate of the search is in the table
    assert s["best_model"]["fit_percent"] >= max(fits) - 1e-9


@pytest.mark.slow
def test_cascaded_tanks_benchmark(tmp_path):
    """Estimated on one experiment, simulated on the other from its input and
    its first 5 outputs: the best linear model's validation RMSE <= 0.76 V
    (the published best linear approximation: 0.757 V) and the nonlinear
    state-space model's <= 0.45 V (PNLSS: 0.450 V)."""
    out = tmp_path / "tanks"
    p = run_module(
        "softarm_drake.sysid", "--data", EST, "--validation", VAL, "--units", "u=V,y=V", "--out", out
    )
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "sysid.json").read_text())
    assert s["units"] == {"t": "s", "u": "V", "y": "V"}
    assert (
        s["validation"]["kind"] == "separate record" and "first 5 outputs" in s["validation"]["initial_state"]
    )
    assert s["validation"]["validation_samples"] == 1024 and s["estimation_samples"] == 1024
    assert s["best_linear_model"]["rmse"]["validation"] <= 0.76
    nl = next(m for m in s["methods"] if m["method"] == "nlss")
    assert nl["rmse"]["validation"] <= 0.45, nl["rmse"]
    assert nl["rmse_units"] == "V" and nl["continuous"]["output_units"] == "V"
    for m in s["methods"]:  # residual tests on both records
        assert "whiteness_ok" in m["residual_tests"]["validation"]
        assert m["residual_tests"]["data"] == "estimation record"
    _best_is_best(s)
    assert (out / "fit.png").stat().st_size > 10_000


def _delayed_record(n, seed, nk=3, x0=0.0):
    """An OE plant with a 3-sample delay under white noise; ``x0`` starts the
    plant away from rest (its initial state, a free response of F)."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.choice([-1.0, 1.0], size=n // 6 + 1), 6)[:n]
    b, f = np.r_[np.zeros(nk), 0.3, 0.2], np.array([1.0, -1.3, 0.42])
    zi = x0 * np.r_[np.ones(len(b) - 1)]
    y = signal.lfilter(b, f, u, zi=zi)[0] + 0.03 * rng.standard_normal(n)
    return Record(np.arange(n) * 0.05, u, y, {"t": "s", "u": "V", "y": "mm"})


@pytest.mark.slow
def test_best_is_never_worse_than_a_model_the_tool_reported(tmp_path):
    """A record with a 3-sample delay, every order searched: the table holds
    each method's result, the ARX and OE references and every candidate, and
    ``best`` is at least as good as each of them."""
    data = tmp_path / "delayed.csv"
    write_csv(data, _delayed_record(1000, 1))
    out = tmp_path / "out"
    p = run_module(
        "softarm_drake.sysid", "--data", data, "--methods", "arx,oe", "--orders", "auto", "--out", out
    )
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "sysid.json").read_text())
    roles = {r["role"] for r in s["table"]}
    assert {"result", "candidate"} <= roles
    oe = next(m for m in s["methods"] if m["method"] == "oe")
    assert oe["order_selection"]["estimated_delay"] in (2, 3) and oe["orders"]["nk"] == 3
    assert all(set(c["orders"]) == {"nb", "nf", "nk"} for c in oe["order_selection"]["candidates"])
    _best_is_best(s)
    assert s["units"] == {"t": "s", "u": "V", "y": "mm"}  # written into the header, read back


def test_a_separate_validation_record_gets_its_own_initial_state():
    """Estimated on one experiment, validated on another that starts away from
    rest: the initial state fitted to the first 5 outputs takes up the
    transient (fit > 97 %), which simulating from rest does not."""
    est, val = _delayed_record(800, 2), _delayed_record(800, 3, x0=3.0)
    r = identify(est, "oe", {"nb": 2, "nf": 2, "nk": 3}, validation=val)
    assert r.fit_percent > 97
    assert r.rmse["validation"] < 0.06
    _, level = simulate(r.num, r.den, est.u - r.u_mean, est.y, len(est.t), with_level=True)
    from_rest = simulate_from_start(r.num, r.den, val.u - r.u_mean, val.y, level, init_samples=0)
    assert np.sqrt(np.mean((val.y - from_rest) ** 2)) > 2 * r.rmse["validation"]
    assert r.residuals["validation"]["samples"] == 800


def test_units_come_from_the_data(tmp_path):
    """``u[V],y[V]`` in the header: V in the record, the JSON and the plots'
    labels; no header units: unknown, never Pa/m; ``--units`` overrides;
    ``t[ms]`` is converted to seconds."""
    rec = _delayed_record(300, 4)
    lines = ["t[ms],u[V],y[V]"] + [
        f"{t * 1e3:.3f},{u},{y}" for t, u, y in zip(rec.t, rec.u, rec.y, strict=True)
    ]
    (tmp_path / "v.csv").write_text("\n".join(lines) + "\n")
    r = read_csv(tmp_path / "v.csv")
    assert r.units == {"t": "s", "u": "V", "y": "V"} and r.dt == pytest.approx(0.05)
    assert display(r.units, "y") == (1.0, "y [V]")
    plain = tmp_path / "plain.csv"
    write_csv(plain, Record(rec.t, rec.u, rec.y))  # no units declared
    assert plain.read_text().startswith("t[s],u,y\n")
    r = read_csv(plain)
    assert r.units == {"t": "s", "u": None, "y": None}
    assert display(r.units, "u") == (1.0, "u (units not declared)")
    assert read_csv(plain, {"y": "deg"}).units["y"] == "deg"
    out = tmp_path / "out"
    p = run_module("softarm_drake.sysid", "--data", tmp_path / "v.csv", "--methods", "oe", "--out", out)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "sysid.json").read_text())
    assert s["units"]["u"] == "V" and s["methods"][0]["continuous"]["input_units"] == "V"
    p = run_module("softarm_drake.sysid", "--data", plain, "--methods", "arx", "--out", tmp_path / "o2")
    s = json.loads((tmp_path / "o2" / "sysid.json").read_text())
    assert s["units"] == {"t": "s", "u": None, "y": None}
    for bad, says in (("u=", "expected u=UNIT"), ("z=V", "expected u=UNIT")):
        p = run_module("softarm_drake.sysid", "--data", plain, "--units", bad, "--out", tmp_path / "o3")
        assert p.returncode == 2 and says in p.stderr and not (tmp_path / "o3").exists()
    (tmp_path / "h.csv").write_text(lines[0].replace("ms", "h") + "\n" + "\n".join(lines[1:]))
    p = run_module("softarm_drake.sysid", "--data", tmp_path / "h.csv", "--out", tmp_path / "o4")
    assert p.returncode == 2 and "time must be in one of s, ms, us" in p.stderr
    p = run_module("softarm_drake.sysid", "--validation", plain, "--out", tmp_path / "o5")
    assert p.returncode == 2 and "--validation needs --data" in p.stderr


# --- independent cross-checks --------------------------------------------------------------
def _tanks():
    return read_csv(EST, {"u": "V", "y": "V"})


def _scaled(rec):
    u = (rec.u - rec.u.mean()) / rec.u.std()
    y = (rec.y - rec.y.mean()) / rec.y.std()
    return u, y


def _finger():
    from softarm_drake.finger.scenario import load_finger_scenario
    from softarm_drake.finger.station import generate_identification_data

    s = load_finger_scenario(
        builtin_path("scenario", "finger_actuator"), "{identification: {duration_s: 30.0}}"
    )
    g = generate_identification_data(s)
    return validate_record(g.t, g.u, g.y, "finger", {"u": "Pa", "y": "m"})


@pytest.fixture(scope="module")
def records():
    return {"tanks": _tanks(), "finger": _finger()}


@pytest.mark.parametrize("name", ["tanks", "finger"])
def test_arx_agrees_with_plain_least_squares(records, name):
    """ARX (sippy) against numpy's least squares on regressors built here."""
    rec = records[name]
    orders = {"na": 2, "nb": 2, "nk": 1}
    r = identify(rec, "arx", orders, split=0.9)
    n = int(len(rec.t) * 0.9)
    u, y = _scaled(Record(rec.t[:n], rec.u[:n], rec.y[:n]))
    phi = np.column_stack([-y[1:-1], -y[:-2], u[1:-1], u[:-2]])
    th, *_ = np.linalg.lstsq(phi, y[2:], rcond=None)
    su, sy = rec.u[:n].std(), rec.y[:n].std()
    np.testing.assert_allclose(r.den, [1.0, th[0], th[1]], rtol=1e-6, atol=1e-9)
    num = np.r_[np.zeros(3 - len(r.num)), r.num]  # (z-form: leading zeros trimmed)
    np.testing.assert_allclose(num, [0.0, th[2] * sy / su, th[3] * sy / su], rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("name", ["tanks", "finger"])
def test_oe_agrees_with_an_independent_simulation_error_fit(records, name):
    """OE (our prediction-error fit: reflection-parametrised F, analytic
    Jacobian, Levenberg-Marquardt) against the same criterion written here
    from scratch (y − μ − B/F u − P/F δ, F's coefficients directly) and
    minimised by scipy's trust-region solver with finite differences. From
    least-squares ARX it reaches our cost (ours is no higher) and our F;
    started at our estimate it finds nothing lower and moves B and F by less
    than a thousandth of their standard errors: ours is that criterion's
    minimum. (B's coefficients themselves agree only to ~1 %: the valley is
    flat along them, 10 mV of gain on the tanks' 1 V noise.)"""
    rec = records[name]
    u, y = _scaled(rec)
    s = pem.Structure(nb=2, nf=2, nk=1)
    fit = pem.fit(s, u, y)
    ours = fit.polys
    n = len(y)
    delta = np.r_[1.0, np.zeros(n - 1)]

    def resid(p):
        b, f, pp, mu = p[:2], np.r_[1.0, p[2:4]], p[4:6], p[6]
        return y - mu - signal.lfilter(np.r_[0.0, b], f, u) - signal.lfilter(pp, f, delta)

    def solve(start):
        return optimize.least_squares(
            resid, start, method="trf", x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=20000
        )

    def cost(p):
        return float(np.mean(resid(p) ** 2))

    phi = np.column_stack([-np.r_[0, y[:-1]], -np.r_[0, 0, y[:-2]], np.r_[0, u[:-1]], np.r_[0, 0, u[:-2]]])
    a = np.linalg.lstsq(phi, y, rcond=None)[0]
    with np.errstate(all="ignore"):
        theirs = solve(np.r_[a[2:], a[:2], 0.0, 0.0, 0.0])
    assert np.all(np.abs(np.roots(np.r_[1.0, theirs.x[2:4]])) < 1)
    assert cost(theirs.x) == pytest.approx(fit.cost, rel=1e-6) and fit.cost <= cost(theirs.x) * (1 + 1e-9)
    np.testing.assert_allclose(ours.f[1:], theirs.x[2:4], rtol=1e-4)
    # started at ours (its P and μ fitted first, by linear least squares)
    w_b = signal.lfilter(np.r_[0.0, ours.b], ours.f, u)
    basis = np.column_stack(
        [signal.lfilter([1.0], ours.f, delta), signal.lfilter([0.0, 1.0], ours.f, delta), np.ones(n)]
    )
    extra = np.linalg.lstsq(basis, y - w_b, rcond=None)[0]
    p0 = np.r_[ours.b, ours.f[1:], extra]
    polished = solve(p0)
    assert cost(polished.x) >= cost(p0) * (1 - 1e-9)
    jac = _jacobian(resid, p0)
    std = np.sqrt(np.diag(cost(p0) * np.linalg.inv(jac.T @ jac)))
    assert np.all(np.abs(polished.x - p0)[:4] < 1e-3 * std[:4]), (polished.x - p0) / std


def _jacobian(f, p, h=1e-7):
    cols = []
    for i in range(len(p)):
        d = np.zeros_like(p)
        d[i] = h * max(1.0, abs(p[i]))
        cols.append((f(p + d) - f(p - d)) / (2 * d[i]))
    return np.column_stack(cols)


# --- the nonlinear state-space model -------------------------------------------------------
def _random_model(nx=2, nh=3, seed=0):
    layout = nlss.Layout(nx, nh)
    rng = np.random.default_rng(seed)
    theta = rng.normal(0, 0.3, layout.n)
    sl = layout.slices()
    theta[sl["A"]] = (np.diag([0.8, 0.5]) + 0.05 * rng.normal(size=(2, 2))).ravel()
    return layout, theta


def test_nlss_jacobian_is_the_derivative_of_its_simulation():
    layout, theta = _random_model()
    u = np.sin(np.arange(120) * 0.2) + 0.3 * np.random.default_rng(1).normal(size=120)
    jac = nlss.jacobian(theta, layout, u)
    h = 1e-6
    for i in range(layout.n):
        d = np.zeros(layout.n)
        d[i] = h
        fd = (nlss.simulate(theta + d, layout, u) - nlss.simulate(theta - d, layout, u)) / (2 * h)
        np.testing.assert_allclose(jac[:, i], fd, rtol=1e-5, atol=1e-7)


def test_nlss_with_its_network_off_is_the_linear_state_space_model():
    """W = 0 and w = 0: the model is (A, B, C, D) plus c, which
    ``scipy.signal.dlsim`` simulates independently."""
    layout, theta = _random_model(seed=2)
    sl = layout.slices()
    theta[sl["W"]] = 0.0
    theta[sl["w"]] = 0.0
    u = np.random.default_rng(3).normal(size=200)
    a = theta[sl["A"]].reshape(2, 2)
    b, c, d = theta[sl["B"]].reshape(2, 1), theta[sl["C"]].reshape(1, 2), theta[sl["D"]].reshape(1, 1)
    _, ref, _ = signal.dlsim((a, b, c, d, 1.0), u, x0=theta[sl["x0"]])
    np.testing.assert_allclose(nlss.simulate(theta, layout, u), ref.ravel() + theta[sl["c"]][0], atol=1e-12)
    # and its linearisation is (A, B, C, D) itself
    for got, want in zip(nlss.linearisation(theta, layout), (a, b, c, d), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-12)


def test_nlss_initial_state_is_recovered_from_the_first_outputs():
    layout, theta = _random_model(seed=4)
    u = np.random.default_rng(5).normal(size=100)
    x0 = np.array([0.7, -0.4])
    y = nlss.simulate(theta, layout, u, x0)
    got = nlss.initial_state(theta, layout, u, y, samples=5)
    np.testing.assert_allclose(nlss.simulate(theta, layout, u, got), y, atol=1e-5)


def test_the_validation_criterion_picks_the_highest_validation_fit():
    """``--criterion validation``: the chosen orders are the candidate with the
    highest validation fit (ARX: least squares, the search is cheap)."""
    from softarm_drake.identification.selection import select_orders

    est, val = _delayed_record(600, 6), _delayed_record(600, 7, x0=1.0)
    r = select_orders(est, "arx", criterion="validation", validation=val)
    fits = [c["validation_fit_percent"] for c in r.selection["candidates"]]
    assert r.selection["criterion"] == "validation"
    assert r.fit_percent >= max(fits) - 1e-9
    bic = select_orders(est, "arx", criterion="bic", validation=val)
    assert bic.criteria["bic"] <= min(c["bic"] for c in bic.selection["candidates"]) + 1e-12
