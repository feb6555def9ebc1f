"""Logged against recomputed valve commands (``replay --rerun``): the
regression test of a controller change on a rig log.

Commands are matched by (trial, sequence). The comparison is of the five
set-points each command carries (the controller's output; a VENT sent for a
link fault still carries them).
"""

from __future__ import annotations

import numpy as np

from softarm_drake.arm.params import CHANNELS
from softarm_drake.io.figures import save_figure, subplots
from softarm_drake.io.tables import markdown_table, sig


def compare_commands(trials, computed: dict, tolerance_pa: float) -> dict:
    """``trials``: the replayed :class:`~.record.TrialLog` s; ``computed``:
    (trial, sequence) -> 5 pressures. Returns the report (JSON-ready)."""
    rows, missing = [], []
    for tr in trials:
        for seq in sorted(tr.commands):
            got = computed.get((tr.trial, seq))
            if got is None:
                missing.append([tr.trial, seq])
                continue
            rows.append((tr.trial, seq, np.asarray(tr.commands[seq].pressure_pa, dtype=float), got))
    if not rows:
        return {"commands_compared": 0, "identical": False, "not_recomputed": missing}
    logged = np.array([r[2] for r in rows])
    recomputed = np.array([r[3] for r in rows])
    diff = recomputed - logged
    bad = np.abs(diff) > tolerance_pa
    per_channel = {}
    for i, name in enumerate(CHANNELS):
        first = int(np.argmax(bad[:, i])) if bad[:, i].any() else None
        per_channel[name] = {
            "max_abs_diff_pa": float(np.max(np.abs(diff[:, i]))),
            "rms_diff_pa": float(np.sqrt(np.mean(diff[:, i] ** 2))),
            "commands_differing": int(bad[:, i].sum()),
            "first_differing": None
            if first is None
            else {"trial": rows[first][0], "sequence": rows[first][1]},
        }
    per_trial = {}
    for (trial, _seq, _, _), d in zip(rows, np.abs(diff), strict=True):
        per_trial[trial] = max(per_trial.get(trial, 0.0), float(d.max()))
    worst = np.unravel_index(int(np.argmax(np.abs(diff))), diff.shape)
    return {
        "commands_compared": len(rows),
        "tolerance_pa": tolerance_pa,
        "identical": not bad.any() and not missing,
        "commands_differing": int(bad.any(axis=1).sum()),
        "max_abs_diff_pa": float(np.max(np.abs(diff))),
        "worst": {"trial": rows[worst[0]][0], "sequence": rows[worst[0]][1], "channel": CHANNELS[worst[1]]},
        "per_channel": per_channel,
        "max_abs_diff_per_trial_pa": {str(k): v for k, v in sorted(per_trial.items())},
        "not_recomputed": missing,
    }


def report_lines(report: dict) -> list[str]:
    """A table of the per-channel differences for the terminal."""
    if not report["commands_compared"]:
        return ["no command could be compared"]
    head = (
        f"{report['commands_compared']} commands compared: "
        + ("identical" if report["identical"] else f"{report['commands_differing']} differ")
        + f" (tolerance {report['tolerance_pa']:g} Pa)"
    )
    table = markdown_table(
        ["channel", "max |diff| (Pa)", "RMS diff (Pa)", "differing", "first (trial, seq)"],
        [
            [
                name,
                sig(c["max_abs_diff_pa"]),
                sig(c["rms_diff_pa"]),
                c["commands_differing"],
                "-"
                if c["first_differing"] is None
                else f"{c['first_differing']['trial']}, {c['first_differing']['sequence']}",
            ]
            for name, c in report["per_channel"].items()
        ],
    )
    return [head, *table.splitlines()]


def plot_commands(path, trial_log, computed: dict, timeline) -> None:
    """Logged vs recomputed set-points of one trial, per channel, and their difference (kPa)."""
    seqs = sorted(s for s in trial_log.commands if (trial_log.trial, s) in computed)
    t = np.array([0.0 if s == 0 else timeline.control_update_time(s - 1) for s in seqs])
    logged = np.array([trial_log.commands[s].pressure_pa for s in seqs], dtype=float) * 1e-3
    recomputed = np.array([computed[(trial_log.trial, s)] for s in seqs], dtype=float) * 1e-3
    fig, axes = subplots(len(CHANNELS), 2, figsize=(11, 9), sharex=True)
    for i, name in enumerate(CHANNELS):
        left, right = axes[i]
        left.step(t, logged[:, i], where="post", color="tab:blue", label="logged")
        left.step(t, recomputed[:, i], where="post", color="tab:orange", ls="--", label="recomputed")
        left.set_ylabel(f"{name} (kPa)")
        right.step(t, recomputed[:, i] - logged[:, i], where="post", color="tab:red")
        right.set_ylabel(f"{name} diff (kPa)")
        for ax in (left, right):
            ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    axes[-1][0].set_xlabel("trial time (s)")
    axes[-1][1].set_xlabel("trial time (s)")
    fig.suptitle(f"Valve commands of trial {trial_log.trial}: logged vs recomputed offline")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
