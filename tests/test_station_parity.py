"""Every station means the same thing to Drake: the simulated station, the
rig's hardware interface and a run log played back have the same ports
*and* the same direct-feedthrough structure, and no controller or target
source feeds an input straight through to an output (``docs/architecture.md``,
*Stations*). A controller with feedthrough would build against one station
and make an algebraic loop with another."""

import dataclasses as dc

import pytest
from pydrake.lcm import DrakeLcm

from softarm_drake.config.scenario import load_scenario
from softarm_drake.controllers.protocol import Controller
from softarm_drake.controllers.settings import law_of_kind
from softarm_drake.signals import STATION_INPUTS, STATION_OUTPUTS
from softarm_drake.stations.log import MakeLogStation
from softarm_drake.stations.log_record import RunRecord
from softarm_drake.stations.rig import MakeRigStation
from softarm_drake.stations.sim import MakeSimStation

from .conftest import DIAGRAMS


def feedthrough(system) -> dict:
    """(input name, output name) -> HasDirectFeedthrough, for every pair."""
    return {
        (
            system.get_input_port(i).get_name(),
            system.get_output_port(o).get_name(),
        ): system.HasDirectFeedthrough(i, o)
        for i in range(system.num_input_ports())
        for o in range(system.num_output_ports())
    }


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(DIAGRAMS / "rig.yaml")


@pytest.fixture(scope="module")
def stations(scenario):
    record = RunRecord(DIAGRAMS / "rig.yaml", {}, scenario, [], "", [], 0, None)
    return {
        "sim": MakeSimStation(dc.replace(scenario, station="sim")),
        "rig": MakeRigStation(scenario, lcm=DrakeLcm("memq://")),
        "log": MakeLogStation(scenario, record),
    }


def test_the_three_stations_agree_on_feedthrough_pair_by_pair(stations):
    tables = {name: feedthrough(st.diagram) for name, st in stations.items()}
    pairs = {(i, o) for i in STATION_INPUTS for o in STATION_OUTPUTS}
    for name, table in tables.items():
        assert set(table) == pairs, name
    assert tables["sim"] == tables["rig"] == tables["log"]
    assert not any(tables["sim"].values())  # pressure_command reaches no output in the same step


@pytest.mark.parametrize("kind", ["pid_ilc", "pid", "fopid", "mpc"])
def test_no_controller_feeds_an_input_through(scenario, stations, kind):
    from softarm_drake.simulation.diagram import make_controller

    controller = make_controller(dc.replace(scenario, control_law=law_of_kind(kind)), stations["sim"])
    assert not any(feedthrough(controller).values()), kind
    # and it offers what the trial runner reads of a controller, declared once
    assert isinstance(controller, Controller), kind


def test_the_replayed_controller_and_the_target_have_no_feedthrough(scenario):
    from softarm_drake.controllers.target import TargetSource
    from softarm_drake.replaying.controller import LoggedCommands
    from softarm_drake.timeline import make_timeline

    c = scenario.controller
    tl = make_timeline(scenario.simulation.time_step_s, scenario.camera, c.period_s, c.offset_s, 0.05)
    record = RunRecord(DIAGRAMS / "rig.yaml", {}, scenario, [], "", [], 0, None)
    replayed = LoggedCommands(record=record, timeline=tl, period_s=c.period_s, offset_s=c.offset_s)
    assert not any(feedthrough(replayed).values())
    assert isinstance(replayed, Controller)
    assert feedthrough(TargetSource(target_m=[0.1, 0.1, 0.7])) == {}  # no inputs at all
