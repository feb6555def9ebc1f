"""Excitation records in a rig's own declared units (``softarm_drake.modelfit.records``)."""

import csv

import numpy as np
import pytest

from softarm_drake.errors import InputError
from softarm_drake.modelfit.fit import Record
from softarm_drake.modelfit.records import read_csv, write_csv

#: SI column -> (the rig's column, its value per SI unit): pressures in kPa, bar and psi, lengths in mm
#: and cm, time in ms
RIG = {
    "t_s": ("t_ms", 1e3),
    "cmd_pea_pa": ("cmd_pea_kPa", 1e-3),
    "cmd_b1_pa": ("cmd_b1_kpa", 1e-3),
    "cmd_b2_pa": ("cmd_b2_bar", 1e-5),
    "cmd_b3_pa": ("cmd_b3_psi", 1 / 6894.757293168),
    "cmd_b4_pa": ("cmd_b4_mbar", 1e-2),
    "tip_x_m": ("tip_x_mm", 1e3),
    "tip_y_m": ("tip_y_mm", 1e3),
    "tip_z_m": ("tip_z_cm", 1e2),
    "chamber_pea_pa": ("chamber_pea_kpa", 1e-3),
    "chamber_b1_pa": ("chamber_b1_kpa", 1e-3),
    "chamber_b2_pa": ("chamber_b2_pa", 1.0),
    "chamber_b3_pa": ("chamber_b3_hPa", 1e-2),
    "chamber_b4_pa": ("chamber_b4_kpa", 1e-3),
}


def _si_record(tmp_path):
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 70.0, 0.05)
    commands = rng.uniform(0.0, 20e3, (len(t), 5))
    tip = rng.normal(0.0, 0.1, (len(t), 3)) + [0.0, 0.0, 0.6]
    tip[np.arange(len(t)) % 4 != 0] = np.nan  # a 5 Hz camera
    rec = Record(t=t, commands=commands, tip=tip, chamber=commands + rng.normal(0, 50, commands.shape))
    path = tmp_path / "si.csv"
    write_csv(path, rec)
    return path


def _in_rig_units(si_path, out_path, rename=RIG):
    with open(si_path, newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    out = [[rename.get(h, (h, 1.0))[0] for h in header]]
    scale = [rename.get(h, (h, 1.0))[1] for h in header]
    for row in rows[1:]:
        out.append([repr(float(c) * k) if c else "" for k, c in zip(scale, row, strict=True)])
    with open(out_path, "w", newline="") as f:
        csv.writer(f).writerows(out)
    return out_path


def test_a_record_in_the_rigs_declared_units_reads_as_the_same_record_in_si(tmp_path):
    si = _si_record(tmp_path)
    rig = _in_rig_units(si, tmp_path / "rig.csv")
    a, b = read_csv(si), read_csv(rig)
    assert np.allclose(a.t, b.t, rtol=1e-12, atol=1e-12)
    for name in ("commands", "tip", "chamber"):
        x, y = getattr(a, name), getattr(b, name)
        assert np.array_equal(np.isnan(x), np.isnan(y))
        assert np.allclose(x[np.isfinite(x)], y[np.isfinite(y)], rtol=1e-9), name
    # the checks still speak SI: a limit in Pa is checked on the converted commands
    with pytest.raises(InputError, match="cmd_b2_pa exceeds the pressure limit 10000 Pa"):
        read_csv(rig, [25e3, 25e3, 10e3, 25e3, 25e3])


@pytest.mark.parametrize(
    "rename, message",
    [
        ({"tip_x_m": ("tip_x_in", 1.0)}, "missing column(s) tip_x_m (or the same quantity in another unit"),
        ({"chamber_b2_pa": ("chamber_b2_kgf", 1.0)}, "give all of chamber_pea_kpa, chamber_b1_kpa"),
    ],
)
def test_a_column_in_a_unit_the_reader_does_not_know_is_named(tmp_path, rename, message):
    si = _si_record(tmp_path)
    rig = _in_rig_units(si, tmp_path / "rig.csv", {**RIG, **rename})
    with pytest.raises(InputError) as err:
        read_csv(rig)
    assert message in str(err.value)


def test_a_column_given_in_two_units_is_refused_by_name(tmp_path):
    si = _si_record(tmp_path)
    lines = si.read_text().splitlines()
    lines = [lines[0] + ",tip_z_mm"] + [line + ",600.0" for line in lines[1:]]
    both = tmp_path / "both.csv"
    both.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match="tip_z_m and tip_z_mm are the same column in two units"):
        read_csv(both)
