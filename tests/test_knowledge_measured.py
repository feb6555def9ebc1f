"""The knowledge database learning from the arm in front of it
(``knowledge add``; ``docs/knowledge.md``, "Learning from the arm"): a run's
learnt outputs stored as a measured entry, preferred at lookup and blended
into nearby ones, refused when they cannot be trusted; and, against a rig
emulator running an arm the controller's model does not describe, trial 1
seeded from the entry a rig run stored meets the control test's reach
criterion where the model-built entry does not."""

import json

import numpy as np
import pytest
import yaml

from .conftest import run_module
from .test_rig import needs_multicast, run_lockstep_pair

BOX = ["0.08", "0.09", "0.65", "0.12", "0.13", "0.69"]  # around the paper's target (0.10, 0.11, 0.67)
#: the emulated arm: 30 % softer (stroke and bend), a 3 kPa fold preload
SOFT = {"full_length_m": 0.584, "full_bend_offset_m": 0.330, "elongation_preload_pa": 3000.0}
LIMITS = {"controller": {"pressure_limit_pa": [18000.0, 25000.0, 25000.0, 25000.0, 25000.0]}}


def _build(tmp_path, name, scenario_text=None):
    scenario = tmp_path / f"{name}.yaml"
    scenario.write_text(yaml.safe_dump({"name": name, **(scenario_text or {})}))
    db = tmp_path / f"{name}.kdb"
    p = run_module(
        "softarm_drake.knowledge", "build", "--scenario", scenario, "--bounds", *BOX, "--out", db, "--quiet"
    )
    assert p.returncode == 0, p.stderr
    return db


def _summary(d):
    return json.loads((d / "summary.json").read_text())


@pytest.mark.slow
def test_a_stored_run_is_preferred_at_its_target_and_blended_near_it(tmp_path):
    """On the simulated station with another arm: ``knowledge add`` stores the
    last trial's set-points; a lookup at that target uses them as they are,
    one 1 cm away is the model's corrected by them, one far away the model's."""
    from softarm_drake.knowledgebase.measured import measured_outputs
    from softarm_drake.knowledgebase.store import KnowledgeStore

    db = _build(tmp_path, "model")
    real = json.dumps({"arm": SOFT, **LIMITS})
    run = tmp_path / "run"
    p = run_module(
        "softarm_drake.simulate", "--trials", "8", "--scenario-text", real, "--out", run, "--quiet"
    )
    assert p.returncode == 0, p.stderr
    p = run_module("softarm_drake.knowledge", "add", run, db, "--to", tmp_path / "learnt.kdb", "--json")
    assert p.returncode == 0, p.stderr
    entry = json.loads(p.stdout)
    assert entry["trial"] == 8 and entry["station"] == "sim" and entry["measured_entries"] == 1
    store = KnowledgeStore(tmp_path / "learnt.kdb")
    model = KnowledgeStore(db)
    assert store.info()["measured_entries"][0]["run"] == str(run.resolve())
    p = run_module("softarm_drake.knowledge", "info", tmp_path / "learnt.kdb")
    assert (
        "measured      at [0.1, 0.11, 0.67] m: trial 8 of" in p.stdout
        and "(sim station, 8 trials)" in p.stdout
    )
    import csv

    with open(run / "trajectory.csv") as f:
        rows = list(csv.DictReader(f))
    from softarm_drake.config.scenario import scenario_from_text

    c = scenario_from_text((run / "scenario.yaml").read_text(), "scenario.yaml").controller
    want = measured_outputs(rows, 8, period_s=c.period_s, offset_s=c.offset_s, steps=50)
    out, point, how = store.outputs_for([0.1, 0.11, 0.67])
    assert how["source"] == "measured" and np.array_equal(out, np.round(want))
    near, _, how = store.outputs_for([0.11, 0.11, 0.67])
    m_near, _, _ = model.outputs_for([0.11, 0.11, 0.67])
    m_at, _, _ = model.outputs_for([0.1, 0.11, 0.67])
    assert how["source"] == "model + measured" and how["entries"][0]["weight"] == pytest.approx(np.exp(-1.0))
    assert np.allclose(near, np.clip(m_near + np.exp(-1.0) * (np.round(want) - m_at), 0, None))
    far, _, how = store.outputs_for([0.08, 0.09, 0.65])
    assert how["source"] == "model" and np.array_equal(far, model.outputs_for([0.08, 0.09, 0.65])[0])
    # the data are checked: a flipped byte in the measured block is refused
    raw = bytearray((tmp_path / "learnt.kdb").read_bytes())
    raw[-3] ^= 0xFF
    (tmp_path / "bad.kdb").write_bytes(bytes(raw))
    p = run_module("softarm_drake.knowledge", "info", tmp_path / "bad.kdb")
    assert p.returncode == 2 and "checksum mismatch" in p.stderr
    # adding the same target again replaces the entry
    p = run_module("softarm_drake.knowledge", "add", run, tmp_path / "learnt.kdb", "--json")
    assert json.loads(p.stdout)["replaced"] == 1 and json.loads(p.stdout)["measured_entries"] == 1


@pytest.mark.parametrize(
    "setup, said",
    [
        ("missing", "not a run directory of simulate"),
        ("tracking", "a tracking run"),
        ("bad_trial", "not trial 7"),
        ("vented", "vented"),
        ("outside", "outside the database grid"),
    ],
)
def test_knowledge_add_refuses_what_it_cannot_trust(tmp_path, setup, said):
    db = _build(tmp_path, "model")
    run = tmp_path / "run"
    if setup == "tracking":
        p = run_module(
            "softarm_drake.simulate",
            "--scenario",
            "paper_obstacle_tracking",
            "--duration",
            "1",
            "--out",
            run,
            "--quiet",
        )
    elif setup == "outside":
        p = run_module(
            "softarm_drake.simulate",
            "--trials",
            "1",
            "--duration",
            "2",
            "--target",
            "0.0",
            "0.0",
            "0.62",
            "--out",
            run,
            "--quiet",
        )
    elif setup != "missing":
        p = run_module("softarm_drake.simulate", "--trials", "1", "--duration", "2", "--out", run, "--quiet")
    if setup == "vented":
        s = _summary(run)
        s["trials"][0]["vented"] = True
        (run / "summary.json").write_text(json.dumps(s))
    before = db.read_bytes()
    extra = ["--trial", "7"] if setup == "bad_trial" else []
    p = run_module("softarm_drake.knowledge", "add", run, db, *extra)
    assert p.returncode == 2 and said in p.stderr, p.stderr
    assert db.read_bytes() == before


@pytest.mark.slow
@needs_multicast
def test_a_rig_runs_entry_seeds_trial_1_where_the_models_does_not(tmp_path):
    """The emulator runs the soft arm; the controller has the default model.
    Trial 1 seeded from the model-built database misses the reach criterion
    (x and z within 2 mm by 5 s, y by 8 s); after a 10-trial rig run stored
    with ``knowledge add``, trial 1 seeded from it meets it."""
    db = _build(tmp_path, "model", LIMITS)
    text = json.dumps({"rig": {"link_timeout_s": 10.0}, **LIMITS})
    emulated = json.dumps({"rig": {"link_timeout_s": 10.0}, "arm": SOFT})

    def on_the_rig(out, trials, knowledge):
        """One controller run against a fresh emulator of the soft arm (it stops at the run's SHUTDOWN)."""
        run_lockstep_pair(
            tmp_path, trials=trials, out=out, emu_out=f"{out}_emu", rig_args=("--knowledge", knowledge),
            emu_text=emulated, rig_text=text, wait_s=120,
        )  # fmt: skip

    on_the_rig("model_trial1", 1, db)
    on_the_rig("learn", 10, db)
    p = run_module(
        "softarm_drake.knowledge", "add", tmp_path / "learn", db, "--to", tmp_path / "rig.kdb", "--json"
    )
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["station"] == "rig"
    on_the_rig("rig_trial1", 1, tmp_path / "rig.kdb")
    limit = np.array([5.0, 8.0, 5.0])
    model = _summary(tmp_path / "model_trial1")
    rig = _summary(tmp_path / "rig_trial1")
    assert model["knowledge"]["source"] == "model" and rig["knowledge"]["source"] == "measured"
    reach_model = np.array(model["trials"][0]["reach_time_s"], float)
    reach_rig = np.array(rig["trials"][0]["reach_time_s"], float)
    assert np.all(reach_rig <= limit), reach_rig
    assert not np.all(reach_model <= limit), reach_model
