"""Write a :class:`~mt_robot.analysis.report.Report`: CSV tables, PNG plots, JSON, text.

Files in the output folder (columns and keys: docs/bags.md, "The report"):

* ``bacs.csv``: one row per intended bac;
* ``cycles.csv``: one row per measured gait cycle;
* ``transport.csv``: ``T`` and ``D_hat`` at every odometry sample from the gait start;
* ``summary.json``: every figure of the printed summary, the gait parameters and the
  simulator settings in force, and what is missing;
* ``tau_u_cdf.png``, ``v_ratio_cdf.png``, ``transport.png``, ``bac_raster.png``
  (matplotlib, Agg backend, no display needed); a plot whose data is missing is left out.

:func:`write_report` writes them all or none (see there).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from mt_robot.analysis import stats
from mt_robot.analysis.bacs import contact_intervals, intended_windows
from mt_robot.analysis.report import Report, find_value
from mt_robot.analysis.stretch import GAIT_START
from mt_robot.common.outputs import naming, write_all_or_none
from mt_robot.model.transport import duration_cdf

NS = 1e9
#: Every file a report can have. A run removes those of them it does not write from its
#: folder, and no other file there (the folder may hold the user's own files).
REPORT_FILES = ("bacs.csv", "cycles.csv", "transport.csv", "summary.json", "tau_u_cdf.png",
                "v_ratio_cdf.png", "transport.png", "bac_raster.png")


def _seconds(ns: int | None) -> float | None:
    return None if ns is None else ns / NS


def _relative(report: Report, ns: int) -> float:
    """Seconds since the gait start (or since the first intended sample)."""
    origin = report.t0 if report.t0 is not None else 0
    return (ns - origin) / NS


def write_report(report: Report, out: Path, made_for_it: bool = False) -> list[Path]:
    """Write the whole report (tables, summary, plots) into the existing folder ``out``,
    all or nothing, removing the files of an earlier report this one does not have (e.g.
    ``cycles.csv`` when this bag has no cycle), so that ``out`` never mixes two reports:
    :func:`~mt_robot.common.outputs.write_all_or_none`. Returns the paths."""
    def write(folder: Path) -> list[Path]:
        return [*write_tables(report, folder), write_summary(report, folder),
                *write_plots(report, folder)]
    return write_all_or_none(out, write, REPORT_FILES, made_for_it)


def write_tables(report: Report, out: Path) -> list[Path]:
    """Write the CSV tables; return their paths."""
    written = []
    path = out / "bacs.csv"
    with naming(path), open(path, "w", newline="", encoding="utf-8") as stream:
        table = csv.writer(stream)
        table.writerow(["leg", "leg_index", "cycle", "start", "tau", "c1", "tau_u", "lost",
                        "tau_u_over_tau"])
        for bac in report.bacs:
            table.writerow([bac.leg, bac.leg_index, bac.cycle,
                            f"{_relative(report, bac.start):.9f}", f"{bac.tau / NS:.9f}",
                            _fmt(_seconds(bac.c1)), _fmt(_seconds(bac.tau_u)),
                            int(bac.lost) if bac.observed else "", _fmt(bac.ratio)])
    written.append(path)
    if report.cycles:
        path = out / "cycles.csv"
        with naming(path), open(path, "w", newline="", encoding="utf-8") as stream:
            table = csv.writer(stream)
            table.writerow(["cycle", "start", "end", "displacement", "velocity",
                            "v_over_v_open", "bacs", "lost", "clean"])
            for cycle in report.cycles:
                ratio = cycle.velocity / report.v_open if report.v_open else None
                table.writerow([cycle.index, f"{_relative(report, cycle.start):.9f}",
                                f"{_relative(report, cycle.end):.9f}",
                                f"{cycle.displacement:.9g}", f"{cycle.velocity:.9g}",
                                _fmt(ratio), cycle.bacs, cycle.lost, int(cycle.clean)])
        written.append(path)
    if report.transport is not None:
        path = out / "transport.csv"
        with naming(path), open(path, "w", newline="", encoding="utf-8") as stream:
            table = csv.writer(stream)
            table.writerow(["T", "D_hat"])
            for t, d in zip(*report.transport):
                table.writerow([f"{t:.9f}", f"{d:.9g}"])
        written.append(path)
    return written


def _fmt(value: float | None) -> str:
    return "" if value is None else f"{value:.9g}"


def summary(report: Report) -> dict:
    """The JSON summary (plain types; None for what is not available)."""
    run = report.run
    observed = report.observed
    loss = report.loss
    gait = run.gait_parameters[-1][1] if run.gait_parameters else None
    ratio = report.velocity_ratio
    return {
        "bag": str(run.path),
        "complete": run.complete,
        "damage": run.damage,
        "damage_offset": run.damage_offset,
        "messages": run.message_count,
        "namespace": run.namespace,
        "legs": list(report.legs),
        "contact_source": report.contacts.source if report.contacts else None,
        "effort_threshold": report.contacts.threshold if report.contacts else None,
        "gait_start": _seconds(report.t0),
        "gait_start_source": report.t0_source or None,
        "measured_from": {"rule": report.options.measure_from,
                          "time": _seconds(report.stretch_start),
                          "displacement": report.stretch_offset},
        "body_length": find_value(run.sim_settings, "body_length"),
        "period": _seconds(report.period),
        "period_source": report.period_source or None,
        "bacs": {
            "intended": len(report.bacs),
            "observed": len(observed),
            "lost": loss.lost if loss else None,
            "b_hat": loss.b_hat if loss else None,
            "b_hat_interval": [loss.low, loss.high] if loss else None,
            "confidence": loss.confidence if loss else None,
            "tau_mean": float(np.mean([b.tau for b in report.bacs])) / NS
            if report.bacs else None,
            "c1_mean": float(np.mean([b.c1 for b in observed if not b.lost])) / NS
            if any(not b.lost for b in observed) else None,
            "tau_u_over_tau_mean": float(report.ratios.mean()) if observed else None,
        },
        "fit": vars(report.fit) if report.fit else None,
        "cycles": {"measured": len(report.cycles),
                   "clean": sum(1 for c in report.cycles if c.clean)},
        "v_open": report.v_open,
        "v_open_source": report.v_open_source or None,
        "v_over_v_open": vars(ratio) if ratio else None,
        "transport": None if report.transport is None else {
            "duration": float(report.transport[0][-1]) if len(report.transport[0]) else 0.0,
            "displacement": float(report.transport[1][-1]) if len(report.transport[1])
            else 0.0,
            "T_D": [{"D": d, "T": t} for d, t in report.transport_times],
        },
        "joint_limits": None if report.limits is None else {
            "largest_excursion": report.limits.largest,
            "share_past": report.limits.share, "tolerance": report.limits.tolerance,
            "samples": report.limits.samples},
        "outcome": run.trial_summary.get("outcome") if run.trial_summary else None,
        "trial_summary": run.trial_summary,
        "gait_parameters": gait,
        "sim_settings": run.sim_settings,
        "missing": report.missing,
        "problems": run.problems,
    }


def write_summary(report: Report, out: Path) -> Path:
    """Write ``summary.json``; return its path."""
    path = out / "summary.json"
    with naming(path):
        path.write_text(json.dumps(summary(report), indent=2, allow_nan=False) + "\n",
                        encoding="utf-8")
    return path


def bag_state(run) -> str | None:
    """How much of the bag was read, when not all of it (None for a complete bag): not
    closed or damaged, and where and why reading stopped, in the reader's words."""
    if run.complete:
        return None
    if run.damage is None:
        return "bag not closed: read up to its last complete chunk"
    return f"bag {'damaged' if run.closed else 'not closed'}: read up to the {run.damage_text}"


def _last_stamp(run) -> float | None:
    """The latest header stamp of the robot's sample topics, s (None without any)."""
    stamps = [float(series.stamps[-1]) * 1e-9
              for series in (run.intended, run.measured, run.joint_states, run.odom)
              if series is not None and len(series)]
    return max(stamps) if stamps else None


def summary_text(report: Report) -> str:
    """The few lines ``analyze`` prints."""
    run, loss, fit = report.run, report.loss, report.fit
    state = bag_state(run)
    lines = [f"{run.path}: {run.message_count} messages" + (f" ({state})" if state else "")]
    if run.trial_summary:
        trial = run.trial_summary
        line = (f"trial: {trial.get('outcome')} at t = {trial.get('sim_time', 0.0):.3f} s "
                f"(the simulator's trial_summary")
        end = _last_stamp(run)
        if trial.get("outcome") == "running" and end is not None:
            # its last summary was the start's: the recording was stopped before the trial
            line += f", its last; the bag goes on to t = {end:.3f} s"
        lines.append(line + ")")
    if report.bacs:
        lines.append(f"bacs: {len(report.bacs)} intended on {len(report.legs)} legs, "
                     f"{len(report.observed)} observed"
                     + (f" ({report.contacts.source})" if report.contacts else ""))
    if loss:
        lines.append(f"b-hat = {loss.b_hat:.3f} ({loss.lost}/{loss.n} lost), "
                     f"{loss.confidence:.0%} CI [{loss.low:.3f}, {loss.high:.3f}]")
    if fit:
        lines.append(f"tau_u/tau vs G: KS D = {fit.statistic:.3f}, p = {fit.p_value:.3g} "
                     f"(n = {fit.n}); allowing for the contact samples' step "
                     f"{fit.resolution:.3g}: p <= {fit.p_value_sampled:.3g}")
    if report.cycles:
        lines.append(f"cycles: {len(report.cycles)} measured, "
                     f"{sum(1 for c in report.cycles if c.clean)} clean")
    if report.velocity_ratio:
        r = report.velocity_ratio
        lines.append(f"v/v_open: median {r.median:.3f}, mean {r.mean:.3f} (v_open = "
                     f"{report.v_open:.4g} m/s from {report.v_open_source})")
    if report.options.measure_from != GAIT_START and report.stretch_start is not None:
        lines.append(f"measured from the start line past the start pad: t = "
                     f"{_seconds(report.stretch_start):.3f} s, the head "
                     f"{report.stretch_offset:.3f} m from its start (bacs, cycles and T[D] "
                     "from there on)")
    if report.transport is not None and len(report.transport[0]):
        lines.append(f"transport: {report.transport[1][-1]:.3f} m in "
                     f"{report.transport[0][-1]:.1f} s" + "".join(
                         f"{'; ' if k == 0 else ', '}T[{d:g} m] = "
                         + ("not reached" if t is None else f"{t:.1f} s")
                         for k, (d, t) in enumerate(report.transport_times)))
    if report.limits is not None:
        name, largest = report.limits.worst
        lines.append(f"joints past their limits: {report.limits.share:.1%} of the "
                     f"{report.limits.samples} joint_states samples more than "
                     f"{report.limits.tolerance:g} rad; "
                     + (f"furthest {name}, {largest:.3f} rad" if largest > 0 else "none past"))
    for item in report.missing:
        lines.append(f"missing: {item}")
    for item in run.problems:
        lines.append(f"problem: {item}")
    return "\n".join(lines)


def write_plots(report: Report, out: Path) -> list[Path]:
    """Write the PNG plots the data allows; return their paths."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    written = []

    def save(figure, name: str) -> None:
        path = out / name
        figure.tight_layout()
        with naming(path):
            figure.savefig(path, dpi=120)
        plt.close(figure)
        written.append(path)

    if report.loss is not None:
        figure, axes = plt.subplots(figsize=(5, 4))
        x, f = stats.ecdf(report.ratios)
        axes.step(np.concatenate(([0.0], x)), np.concatenate(([0.0], f)), where="post",
                  label=f"measured (n = {len(x)})")
        u = np.linspace(0.0, 1.0, 101)
        axes.plot(u, duration_cdf(u, report.loss.b_hat), "--",
                  label=f"G, b = {report.loss.b_hat:.3f}")
        title = "CDF of $\\tau_u/\\tau$"
        if report.fit:
            title += f" (KS p = {report.fit.p_value:.2g})"
        axes.set(xlabel="$\\tau_u/\\tau$", ylabel="cumulative fraction", xlim=(0, 1.02),
                 ylim=(0, 1.02), title=title)
        axes.legend(loc="upper left")
        save(figure, "tau_u_cdf.png")
    ratios = report.velocity_ratios
    if len(ratios):
        figure, axes = plt.subplots(figsize=(5, 4))
        x, f = stats.ecdf(ratios)
        axes.step(x, f, where="post")
        axes.set(xlabel="$v/v_{open}$", ylabel="cumulative fraction of cycles",
                 title=f"CDF of $v/v_{{open}}$ ({len(x)} cycles)")
        save(figure, "v_ratio_cdf.png")
    if report.transport is not None and len(report.transport[0]):
        figure, axes = plt.subplots(figsize=(6, 4))
        axes.plot(*report.transport)
        # T_[D] counts from the measured stretch's start: the start line, with pad_exit
        start = None if report.stretch_start is None or report.t0 is None else \
            (report.stretch_start - report.t0) / NS
        if start and start > 0:
            axes.plot([start], [report.stretch_offset], "s", color="C2")
            axes.annotate("start line", (start, report.stretch_offset),
                          textcoords="offset points", xytext=(5, -12))
        for d, t in report.transport_times:
            if t is not None:
                at = (t + (start or 0.0), d + report.stretch_offset)
                axes.plot(*([v] for v in at), "o", color="C1")
                axes.annotate(f"$T_{{[{d:g}]}}$ = {t:.1f} s", at,
                              textcoords="offset points", xytext=(5, -12))
        axes.set(xlabel="T [s]", ylabel="$\\hat{D}(T)$ [m]",
                 title="displacement from the gait start")
        save(figure, "transport.png")
    if report.bacs:
        save(_raster(report, plt), "bac_raster.png")
    return written


def _raster(report: Report, plt):
    """Per leg: intended bac windows (light) and actual contact intervals (dark)."""
    intended = report.run.intended
    flags = np.nan_to_num(intended.position) >= 0.5
    legs = report.legs
    figure, axes = plt.subplots(figsize=(10, 0.35 * len(legs) + 1.2))
    for k in range(len(legs)):
        windows = [(_relative(report, w.start), w.duration / NS)
                   for w in intended_windows(intended.stamps, flags[:, k])]
        axes.broken_barh(windows, (k - 0.4, 0.8), color="C0", alpha=0.3,
                         label="intended bac" if k == 0 else None)
        if report.contacts is not None:
            contacts = [(_relative(report, c.start), c.duration / NS)
                        for c in contact_intervals(report.contacts.stamps,
                                                   report.contacts.flags[:, k])]
            axes.broken_barh(contacts, (k - 0.2, 0.4), color="C0",
                             label="actual contact" if k == 0 else None)
    lost = [b for b in report.bacs if b.lost]
    if lost:
        axes.plot([_relative(report, b.start) + b.tau / NS / 2 for b in lost],
                  [b.leg_index for b in lost], "x", color="C3", label="lost bac")
    axes.set_yticks(range(len(legs)), legs)
    axes.invert_yaxis()
    axes.set_xlabel("time since the gait start [s]")
    axes.set_title("bacs per leg", loc="left")
    axes.set_xlim(_relative(report, int(intended.stamps[0])),
                  _relative(report, int(intended.stamps[-1])))
    axes.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), fontsize="small", ncol=3,
                frameon=False)
    return figure
