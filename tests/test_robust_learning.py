"""Learning that stays safe on an arm it was not designed on (``docs/control.md``,
*Robustness* and *The learning supervisor*): the Q filter, the tolerated
model error in the frequency domain, checked on lifted plants inside and
outside it, and the supervisor's rollback and freeze."""

import dataclasses as dc

import numpy as np
import pytest

from softarm_drake.arm.params import ArmParams, derive_model
from softarm_drake.controllers import lifted_model as lm
from softarm_drake.controllers import output_stage as stage
from softarm_drake.controllers import pid_ilc_law as law
from softarm_drake.controllers.pid_ilc import PidIlcController
from softarm_drake.controllers.settings import PidIlcParams
from softarm_drake.valves.proportional import ValveParams

MODEL = derive_model(ArmParams())
P = dc.replace(PidIlcParams(), output_resolution_pa=0.0)
START = np.array([[0.0, 0.0, 0.604]])
TARGET = np.array([0.100, 0.110, 0.670])
N = 60
FREQS = np.linspace(0.01, 2.5, 250)  # up to the control Nyquist (2.5 Hz)


def _params(cutoff):
    return dc.replace(P, ilc=dc.replace(P.ilc, q_cutoff_hz=cutoff))


@pytest.fixture(scope="module")
def designs():
    return {
        cut: lm.design(MODEL, ValveParams(), _params(cut), 0.025, START, TARGET[None], N)
        for cut in (0.0, 0.5)
    }


def test_q_filter_is_symmetric_contractive_and_passes_constants():
    q = lm.q_filter(150, 0.2, 0.8, 2)
    assert np.allclose(q, q.T)
    eig = np.linalg.eigvalsh(q)
    assert eig.min() > -1e-12 and eig.max() == pytest.approx(1.0)
    np.testing.assert_allclose(q @ np.full(150, 7e3), 7e3, rtol=1e-12)  # a held pressure passes
    alternating = np.where(np.arange(150) % 2 == 0, 1.0, -1.0) * 1e4
    out = q @ alternating  # chatter at the Nyquist rate does not (but for the first and last steps)
    assert np.abs(out[10:-10]).max() < 1.5 * lm.q_gain(2.5, 0.8, 2) * 1e4  # |Q| at the Nyquist rate: 1 %
    assert np.sqrt(np.mean(out**2)) < 0.1 * 1e4
    assert lm.q_filter(150, 0.2, 0.0, 2) is None


def _lifted_run(design, t_true, trials=30):
    """The law on a lifted arm e = e0 + T_true ff (clip inactive): the error norms per trial."""
    n = design.lifted.shape[-1]
    k = np.arange(n // 3)
    wanted = np.tile(design.u_ref[0], n // 3).reshape(-1, 3)
    wanted += 3e3 * np.exp(-k / 8.0)[:, None] * np.array([1.0, 0.8, 1.2])
    e0 = -t_true @ wanted.reshape(-1)
    mem = np.tile(design.u_ref[0], n // 3).reshape(1, -1, 3)
    records = np.zeros((1, n // 3, 6))
    norms = []
    c = dc.replace(P, pressure_limit_pa=[1e9] * 5, ilc=dc.replace(P.ilc, q_cutoff_hz=0.0))
    for trial in range(trials):
        e = e0 + t_true @ mem.reshape(-1)
        records[0, :, 0:3] = e.reshape(-1, 3)
        norms.append(np.linalg.norm(e))
        mem = law.learning_update(c, records, mem, design, TARGET[None], np.array([trial + 1]))
    return np.array(norms)


@pytest.mark.parametrize("gain", [1.3, 1.6])
def test_the_tolerated_uncertainty_predicts_convergence_inside_and_divergence_outside(designs, gain):
    """An arm that answers one control step earlier and ``gain`` times
    stronger than the model (faster valves, stiffer chambers): its model error
    is Δ(f) = gain e^{j2πfTs} - 1, largest at the Nyquist rate. Without the Q
    filter it lies outside the tolerated band W(f) and the lifted learning
    diverges; with it, inside on every axis and frequency, and the learning
    converges with no trial worse than the best by 10 %."""
    delta = np.abs(gain * np.exp(2j * np.pi * FREQS * P.period_s) - 1.0)
    for cut, design in designs.items():
        t_true = design.lifted[0] @ (gain * np.eye(3 * N, k=3))
        w = lm.tolerated_uncertainty(design, _params(cut), FREQS)[0]
        inside = bool(np.all(delta[None] < w))
        rho = max(abs(np.linalg.eigvals(lm.learning_operator(design, t_true[None])[0])))
        norms = _lifted_run(design, t_true)
        if cut == 0.0:
            assert not inside and rho > 1.0
            assert norms[-1] > 10 * norms.min()  # the law as designed for the model diverges
        else:
            assert inside and rho < 1.0
            best = np.minimum.accumulate(norms)
            assert np.all(norms[1:] <= 1.10 * best[:-1])
            assert norms[-1] < 0.1 * norms[0]


def test_outside_even_the_filtered_band_the_lifted_law_diverges(designs):
    """A sign error in the slow band (an arm that bends the other way at
    every other step, 3x stronger) is outside what any learning gain can
    tolerate: the filtered law diverges too, which is what the supervisor
    is for (next tests)."""
    design = designs[0.5]
    flip = np.diag(np.where((np.arange(3 * N) // 3) % 2 == 0, 1.0, -1.0))
    t_true = design.lifted[0] @ (3.0 * flip)
    rho = max(abs(np.linalg.eigvals(lm.learning_operator(design, t_true[None])[0])))
    assert rho > 1.0


# --- the supervisor, on the LeafSystem's own update ---------------------------------------


class _Bench:
    """A PidIlcController of 2 s trials (10 steps) whose trial errors the test sets."""

    def __init__(self, cutoff=0.5, **supervisor):
        ilc = dc.replace(P.ilc, q_cutoff_hz=cutoff, supervisor=dc.replace(P.ilc.supervisor, **supervisor))
        self.c = PidIlcController(
            params=dc.replace(P, ilc=ilc),
            trial_duration_s=2.0,
            arm_model=MODEL,
            valve_params=ValveParams(),
            time_step=0.025,
            start_m=START[0],
        )
        self.ctx = self.c.CreateDefaultContext()
        self.c.GetInputPort("target").FixValue(self.ctx, TARGET)
        self.c.GetInputPort("tip_measurement").FixValue(self.ctx, TARGET)
        self.c.GetInputPort("tip_valid").FixValue(self.ctx, [1.0])
        self.c.GetInputPort("tip_timestamp").FixValue(self.ctx, [1.85])

    def trial(self, rmse_m, memory_wiggle_pa=0.0):
        """End a trial whose measured error has RMS ``rmse_m`` per axis; returns the report."""
        n = self.c.steps_per_trial
        self.ctx.SetTime(1.85)
        fb = stage.FeedbackState.unpack(self.ctx.get_discrete_state(0).get_value())
        fb.k[:] = n - 1
        fb.last_valid_t[:] = fb.last_frame_t[:] = 1.6
        self.ctx.get_mutable_discrete_state(0).SetFromVector(fb.pack()[0])
        self.c.GetInputPort("tip_measurement").FixValue(self.ctx, TARGET + np.asarray(rmse_m))
        rec = np.full((n, 6), 0.0)
        rec[:, 0:3] = np.asarray(rmse_m)
        self.ctx.get_mutable_discrete_state(1).SetFromVector(rec.ravel())
        if memory_wiggle_pa:
            mem = self.c.memory(self.ctx) + memory_wiggle_pa * np.where(np.arange(n) % 2 == 0, 1, -1)[:, None]
            self.ctx.get_mutable_discrete_state(2).SetFromVector(mem.ravel())
        new = self.c.EvalUniquePeriodicDiscreteUpdate(self.ctx)
        self.ctx.SetDiscreteState(new)
        return self.c.learning_report(self.ctx)


def test_the_supervisor_rolls_back_a_rise_then_freezes_learning():
    b = _Bench(max_rollbacks=1)
    assert b.trial([0.010, 0.010, 0.010])["event"] == ""  # trial 1: the best so far
    mem_after_1 = b.c.memory(b.ctx).copy()
    r = b.trial([0.008, 0.009, 0.0055])  # trial 2 improves: learning goes on
    assert r["event"] == "" and r["best_trial"] == 2 and r["gain_scale"] == 1.0
    best_memory = mem_after_1  # the memory trial 2 ran with
    r = b.trial([0.008, 0.009, 0.0086])  # trial 3: z rose 5.5 -> 8.6 mm
    assert r["event"].startswith("learning rolled back at trial 3: z error rose 5.5 -> 8.6 mm")
    assert r["gain_scale"] == pytest.approx(0.5) and not r["frozen"]
    np.testing.assert_allclose(b.c.memory(b.ctx), best_memory)
    r = b.trial([0.0081, 0.009, 0.0095])  # trial 4 rises again: frozen at trial 2's memory
    assert r["frozen"] and r["event"].startswith("learning frozen at trial 4: z error rose 5.5 -> 9.5 mm")
    np.testing.assert_allclose(b.c.memory(b.ctx), best_memory)
    r = b.trial([0.02, 0.02, 0.02])  # frozen: nothing changes any more
    assert r["frozen"] and r["event"] == ""
    np.testing.assert_allclose(b.c.memory(b.ctx), best_memory)


def test_noise_below_the_floor_is_no_rise():
    b = _Bench()
    b.trial([0.0002, 0.0002, 0.0002])
    r = b.trial([0.0004, 0.0004, 0.0004])  # +100 %, but 0.2 mm: below the 0.5 mm floor
    assert r["event"] == "" and r["rollbacks"] == 0


def test_an_update_that_chatters_is_refused():
    b = _Bench(cutoff=0.0, chatter_limit_pa=1000.0)  # no Q filter: it would remove the alternation
    b.trial([0.010, 0.010, 0.010])
    before = b.c.memory(b.ctx).copy()
    # a memory that alternates 2 kPa step to step: the unfiltered update from it keeps alternating
    r = b.trial([0.009, 0.009, 0.009], memory_wiggle_pa=2000.0)
    assert "alternates" in r["event"] and r["rollbacks"] >= 1
    np.testing.assert_allclose(b.c.memory(b.ctx), before)
    assert max(law.chatter(b.c.memory(b.ctx)[None])[0]) <= 1000.0
    assert b.c.learning_report(b.ctx)["best_trial"] == 1


def test_chatter_measures_step_to_step_alternation():
    n = 50
    smooth = np.linspace(0, 5e3, n)[None, :, None].repeat(3, axis=2)
    assert law.chatter(smooth).max() < 1e-9
    alt = smooth + 1e3 * np.where(np.arange(n) % 2 == 0, 1, -1)[None, :, None]
    np.testing.assert_allclose(law.chatter(alt)[0], 2e3, rtol=1e-9)


# --- arms the controller was not designed on (the simulated station's plant section) -------------

VARIANTS = {
    "fast valves": "plant:\n  valves:\n    time_constant_s: 0.02\n",
    "slow exhaust": "plant:\n  valves:\n    time_constant_s: 0.15\n    exhaust_time_constant_s: 0.4\n",
    "3 kPa dead zone": "plant:\n  valves:\n    dead_zone_pa: 3000.0\n",
    "stiffening": (
        "plant:\n  arm:\n    elongation_hardening_fraction: 0.6\n    bending_hardening_fraction: 0.5\n"
    ),
}

#: the learnt input's step-to-step alternation allowed at the end (Pa RMS): well under
#: the supervisor's limit, and a tenth of the 15-22 kPa chatter of a diverging law
CHATTER_BOUND_PA = 800.0


def _run(tmp_path, name, text, trials, scenario="paper_control_test"):
    import json

    from softarm_drake import simulate

    out = tmp_path / name.replace(" ", "_")
    argv = [
        "--scenario",
        scenario,
        "--scenario-text",
        f"name: variant\ntask:\n  trials: {trials}\n{text}",
        "--out",
        str(out),
        "--quiet",
    ]
    assert simulate.main(argv) == 0
    return json.loads((out / "summary.json").read_text())


def assert_learning_is_safe(summary, improvement=0.5):
    """No trial 10 % above the best so far on any axis, the last trial below
    ``improvement`` x the first on every axis, and no chatter."""
    rmse = np.array([t["rmse_m"] for t in summary["trials"]])
    best = np.minimum.accumulate(rmse, axis=0)
    assert np.all(rmse[1:] <= 1.10 * best[:-1] + 1e-12), np.round(rmse * 1e3, 1)
    assert np.all(rmse[-1] < improvement * rmse[0]), np.round(rmse * 1e3, 1)
    chatter = summary["trials"][-1]["learning"]["memory_chatter_pa"]
    assert max(chatter) < CHATTER_BOUND_PA, chatter


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_learning_is_safe_on_plant_variants(tmp_path, name):
    """The design model's family with what a real arm changes (valve speed,
    a slower exhaust, another dead zone, more stiffening): 10 trials, no
    trial worse than the best so far by 10 %, no chatter."""
    assert_learning_is_safe(_run(tmp_path, name, VARIANTS[name], 10))


@pytest.mark.slow
def test_learning_is_safe_on_a_cosserat_rod_arm(tmp_path):
    """The PyElastica Cosserat-rod arm (``diagrams/cosserat_arm.yaml``: extra
    modes, pressure stiffening, chambers that fill faster than they exhaust,
    a 3 kPa dead zone, 20 ms valves), 5 trials of the control test (the
    unfiltered law had already diverged by trial 5). The 30 trials over LCM
    are in the docs with their command."""
    summary = _run(tmp_path, "cosserat", "", 5, scenario="cosserat_arm")
    assert summary["trials"][0]["max_pressure_pa"][0] > 4e3  # the rod held its home by pressure
    assert_learning_is_safe(summary, improvement=0.6)  # trial 5: 15.0 / 15.7 / 18.9 mm of 28.8 / 31.4 / 52.9
