"""Proportional valves: eq. 2, dead zone, DAC quantisation, clamp, lag, bad input."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from softarm_drake.valves import proportional as pv
from softarm_drake.valves.systems import ProportionalValveBank

V = pv.ValveParams()


def test_eq2_and_its_inverse():
    assert pv.voltage_to_pressure(V, 10.0) == pytest.approx(895e3)
    assert pv.voltage_to_pressure(V, 5.0) == pytest.approx(447.5e3)
    u = pv.pressure_to_voltage(pv.ValveParams(dac_bits=0), 20e3)
    assert u == pytest.approx(20e3 / 895e3 * 10)


def test_dead_zone_gives_no_output():
    assert pv.target_pressure(V, 3.9e3) == 0.0
    assert pv.target_pressure(V, 4.2e3) == pytest.approx(4.2e3, abs=pv.pressure_resolution(V))


def test_dac_quantisation_is_12_bit():
    res = pv.pressure_resolution(V)
    assert res == pytest.approx(895e3 / 4095)
    cmd = np.linspace(5e3, 25e3, 997)
    out = pv.target_pressure(V, cmd)
    assert np.all(np.abs(out - cmd) <= res / 2 + 1e-9)
    assert len(np.unique(np.round(out, 6))) < len(cmd)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), -5e3, 5e6])
def test_never_nan_negative_or_above_max(bad):
    out = pv.target_pressure(V, np.array([bad] * 5))
    assert np.all(np.isfinite(out)) and np.all(out >= 0) and np.all(out <= V.pressure_max_pa)
    if not (math.isfinite(bad) and bad > 0):
        assert np.all(out == 0)


def test_first_order_response():
    d = np.zeros(5)
    h, tau = 0.001, V.time_constant_s
    for _ in range(int(tau / h)):
        d = pv.valve_step(V, d, np.full(5, 10e3), h)
    target = pv.target_pressure(V, 10e3)
    assert d[0] / target == pytest.approx(1 - math.exp(-1), rel=1e-6)


@pytest.mark.parametrize("time_step", [0.025, 0.0])
def test_drake_valve_bank_matches_the_model(time_step):
    builder = DiagramBuilder()
    src = builder.AddSystem(ConstantVectorSource(np.array([2e3, 6e3, 12e3, float("nan"), -1.0])))
    valves = builder.AddNamedSystem("valves", ProportionalValveBank(params=V, time_step=time_step))
    builder.Connect(src.get_output_port(), valves.GetInputPort("pressure_command"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(1.0)
    ctx = valves.GetMyContextFromRoot(sim.get_context())
    p = valves.GetOutputPort("pressure").Eval(ctx)
    expect = pv.target_pressure(V, [2e3, 6e3, 12e3, 0, 0]) * (1 - math.exp(-1.0 / 0.1))
    np.testing.assert_allclose(p, expect, rtol=2e-3, atol=1.0)
    assert p[0] == 0 and p[3] == 0 and p[4] == 0
    volts = valves.GetOutputPort("voltage").Eval(ctx)
    assert volts[2] == pytest.approx(pv.pressure_to_voltage(V, 12e3))


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="valves.dead_zone_pa"):
        pv.validate_valve_params(pv.ValveParams(dead_zone_pa=-1))


def test_per_channel_values_override_the_banks_everywhere():
    """``channels`` overrides the bank's dead zone, lags and DAC per channel:
    the steady state, the Drake valve bank's response (stepped by Drake) and
    the fit's open-loop filter all equal ``valve_step`` iterated by hand."""
    from softarm_drake.modelfit import openloop

    v = pv.ValveParams(
        channels={
            "pea": pv.ValveChannel(dead_zone_pa=2500.0, time_constant_s=0.03, exhaust_time_constant_s=0.2),
            "b3": pv.ValveChannel(dac_bits=8, time_constant_s=0.25),
        }
    )
    pv.validate_valve_params(v)
    out = pv.target_pressure(v, np.array([3000.0, 3000.0, 10_000.0, 10_000.0, 10_000.0]))
    assert out[0] > 2500.0 and out[1] == 0.0  # pea's own dead zone, b1 the bank's
    step8 = 895e3 / 255
    assert out[3] == pytest.approx(round(10_000.0 / step8) * step8)  # b3's 8-bit DAC
    assert out[2] == pytest.approx(10_000.0, abs=895e3 / 4095)
    # a command history with rises and falls, held over 10 ms rows of two 5 ms steps
    rng = np.random.default_rng(0)
    commands = np.repeat(rng.uniform(0, 20e3, (20, 5)), 10, axis=0)
    h, n_sub = 0.005, 2
    by_hand = [pv.target_pressure(v, commands[0])]
    for row in commands:
        for _ in range(n_sub):
            by_hand.append(pv.valve_step(v, by_hand[-1], row, h))
    np.testing.assert_allclose(openloop.valve_outputs(v, commands, h * n_sub, n_sub), by_hand, atol=1e-9)
    builder = DiagramBuilder()
    bank = builder.AddSystem(ProportionalValveBank(params=v, time_step=h, home_pressure=by_hand[0]))
    src = builder.AddSystem(ConstantVectorSource(commands[0]))
    builder.Connect(src.get_output_port(), bank.get_input_port())
    sim = Simulator(builder.Build())
    sim.Initialize()
    ctx = sim.get_mutable_context()
    for k, row in enumerate(commands[:40]):
        src.get_mutable_source_value(src.GetMyContextFromRoot(ctx)).SetFromVector(row)
        sim.AdvanceTo((k + 1) * h * n_sub)
        got = bank.get_output_port(0).Eval(bank.GetMyContextFromRoot(ctx))
        np.testing.assert_allclose(got, by_hand[(k + 1) * n_sub], atol=1e-9)
    with pytest.raises(ValueError, match="valves.channels.b2.time_constant_s"):
        pv.validate_valve_params(pv.ValveParams(channels={"b2": pv.ValveChannel(time_constant_s=0.0)}))
