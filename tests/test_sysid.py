"""System identification (``docs/identification.md``): known systems, conversion,
residual tests, the CLI and its bad-input contract."""

import json

import control as ct
import numpy as np
import pytest
from scipy import signal

from softarm_drake.errors import InputError
from softarm_drake.identification import pem
from softarm_drake.identification import polynomials as poly
from softarm_drake.identification.convert import discrete_to_continuous
from softarm_drake.identification.data import Record, validate_record, write_csv
from softarm_drake.identification.methods import (
    DEFAULT_ORDERS,
    LINEAR_METHODS,
    METHODS,
    assess,
    best_of,
    identify,
    parse_orders,
    reference_fit,
)
from softarm_drake.identification.residuals import residual_tests
from softarm_drake.identification.selection import select_orders

from . import sysid_family as family
from .conftest import run_module
from .sysid_family import BJ_ORDERS, DT, bj_record, prbs


@pytest.fixture(scope="module")
def noisy_fits():
    rec = bj_record(noise_std=0.15)
    orders = parse_orders([])
    orders["bj"] = dict(BJ_ORDERS)
    return {m: identify(rec, m, orders[m]) for m in METHODS}


def test_bj_recovers_a_known_box_jenkins_system(noisy_fits):
    """Acceptance 1: poles within 5 %, >= 90 % validation fit."""
    bj = noisy_fits["bj"]
    poles = np.sort(np.abs(bj.poles))
    assert poles == pytest.approx([0.75, 0.9], rel=0.05)
    assert bj.fit_percent >= 90
    assert bj.residuals["whiteness_ok"], bj.residuals
    # the noise model too: D's root
    assert np.roots(bj.noise_den)[0].real == pytest.approx(0.85, rel=0.05)
    # the continuous model has the mapped poles ln(z)/T
    cont = sorted(p[0] for p in bj.continuous["poles"])
    assert cont == pytest.approx(sorted(np.log([0.9, 0.75]) / DT), rel=0.05)


def test_every_method_is_reported_on_the_same_data(noisy_fits):
    for m in METHODS:
        r = noisy_fits[m].to_json()
        assert r["method"] == m
        assert r["fit_percent"] == pytest.approx(noisy_fits[m].fit_percent)
        assert r["discrete"]["dt"] == pytest.approx(DT)
        assert r["discrete"]["den"][0] == pytest.approx(1.0)  # monic, highest power first
        # the JSON's poles are those of its own denominator
        np.testing.assert_allclose(
            np.sort_complex(np.roots(r["discrete"]["den"])), np.sort_complex(noisy_fits[m].poles), atol=1e-9
        )
        assert r["residual_whiteness_ok"] is noisy_fits[m].residuals["whiteness_ok"]
    # OE has the right plant structure: it fits as well as BJ on simulation
    assert noisy_fits["oe"].fit_percent >= 88
    # ARX (equation error, coloured noise) is biased: its residuals are not white
    assert not noisy_fits["arx"].residuals["whiteness_ok"]


def test_noise_free_data_fit_above_99_percent():
    rec = bj_record(noise_std=0.0, n=2000)
    true_orders = {
        "arx": {"na": 2, "nb": 2, "nk": 1},
        "armax": {"na": 2, "nb": 2, "nc": 1, "nk": 1},
        "oe": {"nb": 2, "nf": 2, "nk": 1},
        "bj": BJ_ORDERS,
    }
    for m in LINEAR_METHODS:
        r = identify(rec, m, true_orders[m])
        assert r.fit_percent >= 99, (m, r.fit_percent)


def test_direct_feedthrough_nk0_is_identified():
    """MATLAB's nk = 0 (B starts at q^0), which sippy has no direct way to say."""
    rng = np.random.default_rng(3)
    u = prbs(2000, rng)
    b = np.array([0.4, 0.2])  # 0.4 + 0.2 q^-1
    f = np.array([1.0, -0.8])
    y = signal.lfilter(b, f, u)
    rec = Record(np.arange(2000) * DT, u, y)
    r = identify(rec, "oe", {"nb": 2, "nf": 1, "nk": 0})
    assert r.fit_percent >= 99
    assert r.poles[0].real == pytest.approx(0.8, rel=0.01)
    assert r.num[0] == pytest.approx(0.4, rel=0.02)  # feedthrough kept


def test_d2c_inverts_the_zero_order_hold():
    g = ct.tf([2.0], [1.0, 3.0, 2.0])
    gd = ct.c2d(g, 0.05, "zoh")
    out = discrete_to_continuous(gd.num[0][0], gd.den[0][0], 0.05)
    assert out["method"] == "zoh" and out["delay_s"] == 0
    assert out["den"] == pytest.approx([1.0, 3.0, 2.0], rel=1e-6)
    assert out["num"][-1] == pytest.approx(2.0, rel=1e-6)
    # a pure delay z^-2 is split off as dead time
    out = discrete_to_continuous(gd.num[0][0], np.r_[gd.den[0][0], 0.0, 0.0], 0.05)
    assert out["delay_s"] == pytest.approx(0.10)
    # a pole on the negative real axis has no real log: Tustin, said so
    out = discrete_to_continuous([1.0], [1.0, 0.5], 0.05)
    assert out["method"] == "tustin"


def test_residual_tests_tell_white_from_coloured():
    rng = np.random.default_rng(1)
    e = rng.standard_normal(3000)
    u = rng.standard_normal(3000)
    assert residual_tests(e, u)["whiteness_ok"]
    coloured = signal.lfilter([1.0], [1.0, -0.7], e)
    assert not residual_tests(coloured, u)["whiteness_ok"]
    correlated = e + 0.5 * np.r_[0.0, u[:-1]]  # input leaks into the residual
    res = residual_tests(correlated, u)
    assert not res["independence_ok"]


@pytest.mark.parametrize(
    "spec, message",
    [
        (["foo:na=2"], "METHOD"),
        (["arx:nc=2"], "arx takes na, nb, nk"),
        (["bj:nb=x"], "must be an integer"),
        (["oe:nf=0"], r"must be in \[1, 20\]"),
        (["hammerstein:segments=1"], r"must be in \[2, 20\]"),
        (["bj:automatic"], "bj takes"),
        (["arx"], "METHOD:key=value"),
    ],
)
def test_bad_orders_are_refused(spec, message):
    with pytest.raises(InputError, match=message):
        parse_orders(spec)


def test_record_checks():
    t = np.arange(200) * DT
    u = np.sin(t)
    with pytest.raises(InputError, match="constant"):
        validate_record(t, np.ones(200), u)
    with pytest.raises(InputError, match="uniformly"):
        validate_record(np.r_[t[:100], t[100:] + 0.5], u, u)


# --- prediction-error estimation ------------------------------------------------


@pytest.mark.parametrize(
    "orders",
    [
        {"nb": 3, "nc": 2, "nd": 1, "nf": 2, "nk": 1},  # BJ
        {"na": 2, "nb": 2, "nc": 1, "nk": 0},  # ARMAX with feedthrough
        {"nb": 2, "nc": 1, "nd": 1, "nf": 2, "nk": 2, "segments": 4},  # Hammerstein
    ],
)
def test_pem_jacobian_is_the_derivative_of_the_errors(orders):
    """The analytic Jacobian (filtered signals, chain rule through the
    reflection parametrisation) against central differences."""
    rng = np.random.default_rng(4)
    u, y = rng.standard_normal(400), rng.standard_normal(400)
    s = pem.Structure(**orders)
    knots = np.linspace(-2, 2, s.segments + 1) if s.segments else None
    pred = pem.Predictor(s, u, y, knots)
    theta = 0.3 * rng.standard_normal(pred.n_theta)
    jac = pred.jacobian(theta)
    h = 1e-6
    num = np.column_stack(
        [(pred.errors(theta + h * e) - pred.errors(theta - h * e)) / (2 * h) for e in np.eye(pred.n_theta)]
    )
    assert np.max(np.abs(jac - num)) <= 1e-6 * np.max(np.abs(num))


def test_reflection_parametrisation_covers_exactly_the_stable_polynomials():
    rng = np.random.default_rng(0)
    for _ in range(200):
        theta = rng.uniform(-2.0, 2.0, rng.integers(1, 6))  # |k| <= 0.96: inside the clip of to_theta
        a = poly.from_theta(theta)
        assert np.all(np.abs(np.roots(a)) < 1)
        np.testing.assert_allclose(poly.step_up(poly.step_down(a)), a, atol=1e-9)
    # an unstable polynomial is reflected inside (same magnitude response shape)
    assert np.all(np.abs(np.roots(poly.stabilise([1.0, -2.5, 1.0]))) < 1)


def textbook_bj(seed=0, n=4000):
    """A second-order actuator, ZOH-sampled at 10 ms, input in Pa up to 3e4,
    output in m, one sample of delay, ARMA(1,1) noise (C = 1 + 0.5 q^-1,
    D = 1 - 0.9 q^-1): the kind of data a new user brings."""
    rng = np.random.default_rng(seed)
    g = ct.c2d(ct.tf([0.05 * 64 / 3e4], [1, 2 * 0.6 * 8, 64]), DT)
    b, f = np.squeeze(g.num[0][0]), np.squeeze(g.den[0][0])
    u = np.repeat(rng.uniform(0, 3e4, n // 10 + 1), 10)[:n]
    y0 = signal.lfilter(np.r_[0.0, b], f, u)
    v = signal.lfilter([1.0, 0.5], [1.0, -0.9], rng.standard_normal(n))
    v *= 0.1 * np.std(y0) / np.std(v)
    y = y0 + v
    level = np.mean(y[: n // 2] - y0[: n // 2])
    true_fit = 100 * (
        1
        - np.linalg.norm(y[n // 2 :] - y0[n // 2 :] - level)
        / np.linalg.norm(y[n // 2 :] - y[n // 2 :].mean())
    )
    return Record(np.arange(n) * DT, u, y), np.roots(f), true_fit


def test_bj_does_not_collapse_with_over_specified_default_orders():
    """The default BJ orders (nb 3, nc 3, nd 1, nf 3) and the paper's (nf 2)
    contain the true structure: the fit must match the true model's, not
    collapse to F = 1."""
    rec, true_poles, true_fit = textbook_bj()
    ref = reference_fit(rec, 0.5)
    fits = {}
    for name, orders in (
        ("default", DEFAULT_ORDERS["bj"]),
        ("paper", {"nb": 3, "nc": 3, "nd": 1, "nf": 2, "nk": 1}),
        ("true", {"nb": 2, "nc": 1, "nd": 1, "nf": 2, "nk": 1}),
    ):
        r = assess(identify(rec, "bj", orders), ref)
        fits[name] = r
        assert r.status == "ok", r.failure_reason
        assert r.converged
        assert r.fit_percent >= true_fit - 1.0, (name, r.fit_percent, true_fit)
        assert family.poles_match(true_poles, r.poles), (name, r.poles)
        assert r.residuals["whiteness_ok"], (name, r.residuals["whiteness_statistic"])
    t = fits["true"]
    np.testing.assert_allclose(t.noise_num, [1.0, 0.5], atol=0.05)
    np.testing.assert_allclose(t.noise_den, [1.0, -0.9], atol=0.05)


@pytest.mark.slow
def test_known_family_true_orders():
    """Random plants of order 1-4, delays 0-3, white / ARMA / no noise at
    10-40 dB, inputs and outputs on scales 1e-3 ... 1e5: BJ with the true
    orders fits within 1 point of the true model, finds the poles within 2 %
    (order <= 3; fourth-order plants at 10 dB are beyond any estimator at
    2 %: docs/identification.md), the noise model within 0.05 and white
    residuals, in at least 90 % of the seeds."""
    verdicts = []
    for seed in range(24):
        k = family.make(seed)
        verdicts.append((k, family.verdict(k, identify(k.rec, "bj", k.orders))))

    def rate(key, keep=lambda k: True):
        xs = [v[key] for k, v in verdicts if key in v and keep(k)]
        return sum(xs) / len(xs)

    assert rate("fit") >= 0.9
    assert rate("white") >= 0.9
    assert rate("noise") >= 0.9
    assert rate("poles", lambda k: len(k.f) <= 4) >= 0.9


@pytest.mark.slow
def test_known_family_auto_orders():
    """The order search: BIC-chosen BJ fits within 1 point of the true model."""
    ok = []
    for seed in range(8):
        k = family.make(seed)
        r = select_orders(k.rec, "bj", 0.5)
        ok.append(family.verdict(k, r)["fit"])
        assert r.selection["candidates"], "the search reports its table"
    assert sum(ok) >= 7, ok


@pytest.mark.slow
def test_whiteness_passes_at_about_the_nominal_rate():
    """True-structure BJ fits on BJ data: the 99 % Ljung-Box test must pass
    about 99 % of the time (a test that fails true models is wrong)."""
    passed, independent = 0, 0
    seeds = range(40)
    for seed in seeds:
        rec = bj_record(noise_std=0.15, n=2000, seed=100 + seed)
        r = identify(rec, "bj", BJ_ORDERS)
        passed += r.residuals["whiteness_ok"]
        independent += r.residuals["independence_ok"]
    assert passed >= 0.9 * len(seeds), passed
    assert independent >= 0.85 * len(seeds), independent


def test_arx_from_sippy_is_least_squares():
    """sippy's ARX (kept: it is sound) against an independent least-squares fit."""
    rec = bj_record(noise_std=0.1, n=2000, seed=7)
    r = identify(rec, "arx", {"na": 2, "nb": 2, "nk": 1})
    n = 1000
    u, y = rec.u[:n] - rec.u[:n].mean(), rec.y[:n] - rec.y[:n].mean()
    a, b = pem.arx_ls(y, u, 2, 2, 1)
    np.testing.assert_allclose(np.sort_complex(r.poles), np.sort_complex(np.roots(a)), atol=2e-3)


def test_a_failed_method_is_flagged_and_never_best():
    rec = bj_record(noise_std=0.05, n=2000, seed=2)
    ref = reference_fit(rec, 0.5)
    good = assess(identify(rec, "oe", {"nb": 2, "nf": 2, "nk": 1}), ref)
    bad = identify(rec, "bj", BJ_ORDERS)
    bad.poles = np.array([0.01])  # as if F had collapsed to 1
    bad.fit_percent = good.fit_percent + 1  # and still looked best
    assess(bad, ref)
    assert bad.status == "failed" and "degenerate F" in bad.failure_reason
    assert best_of([good, bad]) is good
    assert bad.to_json()["status"] == "failed"


def test_hammerstein_recovers_a_static_input_map():
    """A saturating static map before a second-order plant: the linear OE
    model cannot follow it, Hammerstein can, and its map is the static map."""
    rng = np.random.default_rng(11)
    n = 4000
    u = np.repeat(rng.uniform(0, 3e4, n // 30 + 1), 30)[:n]

    def static(p):
        return 0.234 * (1 - np.exp(-p / 17.7e3))

    b, f = np.array([0.03, 0.02]), np.array([1.0, -1.5, 0.55])  # unit static gain
    y = signal.lfilter(np.r_[0.0, b], f, static(u)) + 2e-4 * rng.standard_normal(n)
    rec = Record(np.arange(n) * DT, u, y)
    lin = identify(rec, "oe", {"nb": 2, "nf": 2, "nk": 1})
    ham = identify(rec, "hammerstein", {"nb": 2, "nc": 0, "nd": 0, "nf": 2, "nk": 1, "segments": 8})
    assert ham.fit_percent >= 98 > lin.fit_percent + 3, (ham.fit_percent, lin.fit_percent)
    nl = ham.to_json()["input_nonlinearity"]
    knots, values = np.array(nl["knots_u"]), np.array(nl["values_y"])
    # the map is known up to the output offset
    err = values - static(knots)
    assert np.ptp(err) <= 0.01 * np.ptp(static(knots))
    assert dc_gain_of(ham) == pytest.approx(1.0, rel=1e-6)


def dc_gain_of(r):
    return float(np.sum(r.num) / np.sum(r.den))


# --- the command line -------------------------------------------------------------


def _write(path, text):
    path.write_text(text)
    return path


def _good_csv(tmp_path, n=600):
    rec = bj_record(noise_std=0.02, n=n, seed=5)
    # SI: pascals in, metres out
    rec = Record(rec.t, 5000 + 2000 * rec.u, 1e-3 * rec.y)
    path = tmp_path / "log.csv"
    write_csv(path, rec)
    return path


def _bad_csvs(tmp_path):
    good = _good_csv(tmp_path).read_text().splitlines()
    header, rows = good[0], good[1:]
    nan_rows = list(rows)
    nan_rows[10] = nan_rows[10].rsplit(",", 1)[0] + ",nan"
    swapped = list(rows)
    swapped[20], swapped[21] = swapped[21], swapped[20]
    return {
        "missing column": ("t,u\n" + "\n".join(r.rsplit(",", 1)[0] for r in rows), "missing column"),
        "NaN": (header + "\n" + "\n".join(nan_rows), "column y has a non-finite value"),
        "non-monotonic t": (header + "\n" + "\n".join(swapped), "t must increase strictly"),
        "too few samples": (header + "\n" + "\n".join(rows[:40]), "too few samples"),
        "not numbers": (
            header + "\n" + "\n".join(rows[:200]) + "\n1.0,abc,2\n",
            "line 202 is not 3 numbers",
        ),
    }


@pytest.mark.parametrize(
    "case", ["missing column", "NaN", "non-monotonic t", "too few samples", "not numbers"]
)
@pytest.mark.slow
def test_bad_csv_exits_2_and_writes_nothing(tmp_path, case):
    text, message = _bad_csvs(tmp_path)[case]
    data = _write(tmp_path / "bad.csv", text)
    out = tmp_path / "out"
    p = run_module("softarm_drake.sysid", "--data", data, "--out", out, timeout=120)
    assert p.returncode == 2, p.stderr
    assert message in p.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--methods", "arx,n4sid"], "unknown ['n4sid']"),
        (["--orders", "bj:nq=1"], "bj takes"),
        (["--split", "0.99"], "split"),
        (["--criterion", "mdl"], "invalid choice"),
        (["--data", "/nonexistent.csv"], "data file not found"),
    ],
)
@pytest.mark.slow
def test_bad_arguments_exit_2(tmp_path, args, message):
    if "--data" not in args:
        args = ["--data", _good_csv(tmp_path), *args]
    p = run_module("softarm_drake.sysid", *args, "--out", tmp_path / "out", timeout=120)
    assert p.returncode == 2, p.stderr
    assert message in p.stderr
    assert not (tmp_path / "out").exists()


def test_sysid_cli_on_a_csv_writes_the_contract(tmp_path):
    data = _good_csv(tmp_path, n=1200)
    out = tmp_path / "out"
    p = run_module("softarm_drake.sysid", "--data", data, "--methods", "arx,oe", "--out", out, timeout=300)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "sysid.json").read_text())
    assert [m["method"] for m in s["methods"]] == ["arx", "oe"]
    assert s["best"] in ("arx", "oe")
    assert s["failed"] == [] and s["reference"]["method"] in ("arx", "oe")
    for m in s["methods"]:
        assert set(m) >= {"method", "orders", "fit_percent", "discrete", "continuous", "poles", "noise_model"}
        assert set(m) >= {"converged", "cost", "iterations", "status", "criteria"}
        assert "residual_whiteness_ok" in m
        assert set(m["discrete"]) >= {"num", "den", "dt"}
        assert set(m["continuous"]) >= {"num", "den"}
    oe = next(m for m in s["methods"] if m["method"] == "oe")
    assert oe["fit_percent"] > 90
    for png in ("fit.png", "residuals.png", "bode.png", "pzmap.png"):
        assert (out / png).stat().st_size > 10_000


@pytest.mark.slow
def test_sysid_generate_identifies_the_finger(tmp_path):
    """The finger rig's identification experiment, simulated through the
    Drake diagram, then all four structures (short experiment for time)."""
    out = tmp_path / "out"
    short = "{identification: {duration_s: 40.0}}"
    p = run_module("softarm_drake.sysid", "--generate", "--scenario-text", short, "--out", out, timeout=600)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "sysid.json").read_text())
    assert s["source"]["kind"] == "generated"
    assert (out / "data.csv").is_file()
    fits = {m["method"]: m["fit_percent"] for m in s["methods"]}
    assert set(fits) == set(METHODS)
    assert max(fits.values()) > 80, fits
    # the plant is stable: every identified G has its poles inside the unit circle
    for m in s["methods"]:
        assert all(np.hypot(*p) < 1 for p in m["poles"]), m["method"]


@pytest.mark.slow
def test_sysid_cli_order_search_reports_its_table(tmp_path):
    data = _good_csv(tmp_path, n=1200)
    out = tmp_path / "out"
    p = run_module(
        "softarm_drake.sysid",
        "--data",
        data,
        "--methods",
        "oe",
        "--orders",
        "auto",
        "--out",
        out,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    oe = json.loads((out / "sysid.json").read_text())["methods"][0]
    sel = oe["order_selection"]
    assert sel["criterion"] == "bic" and sel["chosen"] == oe["orders"]
    assert len(sel["candidates"]) > 5
    assert all("validation_fit_percent" in c and "bic" in c for c in sel["candidates"])
    # searched in OE's own structure (B/F, no noise model) ...
    assert all(c["method"] == "oe" and set(c["orders"]) == {"nb", "nf", "nk"} for c in sel["candidates"])
    # ... where BIC on coloured noise may add plant poles (docs/identification.md), which buy
    # nothing in simulation: the chosen model simulates as well as the true orders (nb 2, nf 2)
    true = next(c for c in sel["candidates"] if c["orders"] == {"nb": 2, "nf": 2, "nk": 1})
    assert oe["fit_percent"] >= true["validation_fit_percent"] - 0.1


@pytest.mark.parametrize("seed", [0, 18, 20, 22])
@pytest.mark.slow
def test_the_estimate_is_the_global_minimum(seed):
    """Where the poles miss 2 % (fourth-order plants at low SNR) the data
    are the limit, not the optimiser: started from the true parameters, the
    same minimisation reaches no lower cost than the estimate."""
    k = family.make(seed)
    n = len(k.rec.t) // 2
    u, y = k.rec.u[:n], k.rec.y[:n]
    su, sy = u.std(), y.std()
    us, ys = (u - u.mean()) / su, (y - y.mean()) / sy
    s = pem.Structure.of(k.orders)
    ours = pem.fit(s, us, ys)
    pred = pem.Predictor(s, us, ys)
    truth = pem.Polys(a=np.ones(1), b=k.b * su / sy, c=k.c, d=k.d, f=k.f, nk=k.nk)
    from_truth, _ = pem._minimise(pred, pred.theta_of(truth), 400)
    assert ours.cost <= from_truth.cost * (1 + 1e-6), (ours.cost, from_truth.cost)
