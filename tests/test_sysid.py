"""System identification (``docs/identification.md``): known systems, conversion,
residual tests, the CLI and its bad-input contract."""

import json

import control as ct
import numpy as np
import pytest
from scipy import signal

from softarm_drake.errors import InputError
from softarm_drake.identification.convert import discrete_to_continuous
from softarm_drake.identification.data import Record, validate_record, write_csv
from softarm_drake.identification.methods import METHODS, identify, parse_orders
from softarm_drake.identification.residuals import residual_tests

from .conftest import DIAGRAMS, run_module

DT = 0.01
# the known plant G = B/F: poles 0.9 and 0.75, B = 0.5 q^-1 + 0.3 q^-2
F_TRUE = np.array([1.0, -1.65, 0.675])
B_TRUE = np.array([0.0, 0.5, 0.3])
# the known noise model H = C/D = (1 + 0.5 q^-1) / (1 - 0.85 q^-1)
C_TRUE = np.array([1.0, 0.5])
D_TRUE = np.array([1.0, -0.85])
BJ_ORDERS = {"nb": 2, "nc": 1, "nd": 1, "nf": 2, "nk": 1}


def prbs(n, rng, hold=8):
    levels = rng.choice([-1.0, 1.0], size=n // hold + 1)
    return np.repeat(levels, hold)[:n]


def bj_record(noise_std, n=4000, seed=0):
    rng = np.random.default_rng(seed)
    u = prbs(n, rng)
    y = signal.lfilter(B_TRUE, F_TRUE, u)
    if noise_std:
        y = y + signal.lfilter(C_TRUE, D_TRUE, noise_std * rng.standard_normal(n))
    t = np.arange(n) * DT
    return Record(t, u, y)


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
    for m in METHODS:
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
        "not numbers": (header + "\n" + "\n".join(rows[:200]) + "\n1.0,abc,2\n", "is not three numbers"),
    }


@pytest.mark.parametrize(
    "case", ["missing column", "NaN", "non-monotonic t", "too few samples", "not numbers"]
)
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
        (["--data", "/nonexistent.csv"], "data file not found"),
    ],
)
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
    for m in s["methods"]:
        assert set(m) >= {"method", "orders", "fit_percent", "discrete", "continuous", "poles"}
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
    scen = tmp_path / "finger.yaml"
    text = (DIAGRAMS / "finger_actuator.yaml").read_text()
    scen.write_text(text.replace("duration_s: 120.0", "duration_s: 40.0"))
    out = tmp_path / "out"
    p = run_module("softarm_drake.sysid", "--generate", "--scenario", scen, "--out", out, timeout=600)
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
