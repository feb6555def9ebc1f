"""Design models and the three controllers designed on them (PID and FOPID
tuned by the chosen criterion, MPC on the model), for the finger and for an
identified model."""

import dataclasses as dc
import json
import math
from pathlib import Path

import control as ct
import numpy as np

from softarm_drake.errors import InputError


@dc.dataclass
class DesignModel:
    """An identified discrete model G = num/den at ``dt`` (u: Pa, y: m),
    incremental from rest, with its continuous form (d2c) and dead time."""

    dt: float
    num: list
    den: list
    continuous_num: list
    continuous_den: list
    delay_s: float
    method: str
    fit_percent: float
    source: str

    def discrete(self) -> ct.TransferFunction:
        return ct.tf(self.num, self.den, self.dt)

    def at(self, dt: float) -> ct.StateSpace:
        """The model sampled at ``dt``: itself at its own rate, else its
        continuous form ZOH-sampled with the dead time rounded to samples."""
        if math.isclose(dt, self.dt, rel_tol=1e-9):
            return ct.ss(self.discrete())
        g = ct.sample_system(ct.ss(ct.tf(self.continuous_num, self.continuous_den)), dt, method="zoh")
        k = int(round(self.delay_s / dt))
        if k:
            g = ct.series(ct.ss(ct.tf([1.0], [1.0] + [0.0] * k, dt)), g)
        return ct.ss(g)

    def dc_gain(self) -> float:
        return float(np.sum(self.num) / np.sum(self.den))


def from_identified(result, source: str) -> DesignModel:
    """From a :class:`softarm_drake.identification.methods.Identified`."""
    j = result.to_json()
    return _from_json(j, source)


def _from_json(j: dict, source: str) -> DesignModel:
    c = j["continuous"]
    return DesignModel(
        dt=float(j["discrete"]["dt"]),
        num=list(j["discrete"]["num"]),
        den=list(j["discrete"]["den"]),
        continuous_num=list(c["num"]),
        continuous_den=list(c["den"]),
        delay_s=float(c.get("delay_s", 0.0)),
        method=j["method"],
        fit_percent=float(j["fit_percent"]),
        source=source,
    )


def load_sysid(path: Path, method: str | None = None) -> DesignModel:
    """The best (or the named) model of a ``sysid.json``."""
    path = Path(path)
    if not path.is_file():
        raise InputError(
            f"identified model not found: {path} (make one with: python -m softarm_drake.sysid --generate "
            f"--out {path.parent})"
        )
    try:
        data = json.loads(path.read_text())
        name = method or data.get("best_linear", data["best"])
        if name is None:
            raise InputError(f"{path}: every identified model failed; nothing to design on")
        chosen = None if method else data.get("best_linear_model")  # a reference or candidate may be it
        j = next(
            m
            for m in data["methods"]
            if m["method"] == name and (chosen is None or m["orders"] == chosen["orders"])
        )
        if "input_nonlinearity" in j:
            raise InputError(
                f"{path}: the {name} model has an input nonlinearity; controllers here are designed on "
                "linear models (choose one with --method oe, bj, armax or arx)"
            )
        if j.get("status") == "failed":
            raise InputError(f"{path}: the {name} model failed ({j.get('failure_reason')}); choose another")
        model = _from_json(j, f"{path} ({name})")
    except (json.JSONDecodeError, KeyError, StopIteration, TypeError, ValueError) as exc:
        raise InputError(f"{path}: not a sysid.json with a usable model ({exc})") from exc
    poles = np.roots(model.den) if len(model.den) > 1 else []
    if np.any(np.abs(poles) >= 1):
        raise InputError(f"{path}: the {name} model is unstable; controllers are designed on stable models")
    if not math.isfinite(model.dc_gain()) or model.dc_gain() == 0:
        raise InputError(f"{path}: the {name} model has no usable DC gain")
    return model
