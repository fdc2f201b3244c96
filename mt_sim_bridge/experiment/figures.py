"""Figures 4B-E and S5 of Chong et al. (2023) from a sweep, each as PNG with a CSV beside it.

* ``fig4b``: per cycle, v / v_open against the cycle's mean tau_u / tau (from the bags), one
  panel per gait, one colour per R_g.
* ``fig4c``: T_[D] against D for the shortest and the longest robot of the first gait, one
  panel per R_g: median and interquartile band, the model's dashed beside them.
* ``fig4d``: the distribution of v / v_open over cycles per N (violins), one panel per R_g,
  the gaits side by side.
* ``fig4e``: box plots of T_[D] per N, one panel per R_g, each gait's box beside the
  first's and the model's dashed box beside each.
* ``speed``: each gait's mean speed (body lengths per cycle) across seeds per N, with the
  standard deviation across seeds as error bars, one panel per R_g (the contact feedback
  comparison, docs/experiments.md).
* ``figS5``: the empirical CDF of tau_u / tau per R_g against the model's
  G(u) = (1 - b) u + b at b = b-hat, one panel per gait.

A trial that did not reach D enters the boxes, bands and medians at the periods it ran
(censored; :mod:`~mt_sim_bridge.experiment.report`), is drawn as a triangle at that value,
and every panel says how many of its trials reached D. Boxes span the quartiles, whiskers
the smallest and largest value.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mt_robot.model.figures import write_csv  # noqa: E402
from mt_robot.analysis import stats  # noqa: E402
from mt_robot.model.transport import duration_cdf  # noqa: E402
from mt_sim_bridge.experiment import report  # noqa: E402
from mt_sim_bridge.experiment.prediction import Prediction  # noqa: E402

DPI = 100
PANEL = (4.6, 3.6)
Predictions = dict[tuple[str, float, int], Prediction]


def _panels(count: int, rows: int = 1):
    columns = max(1, -(-count // rows))
    fig, axes = plt.subplots(rows, columns, figsize=(PANEL[0] * columns, PANEL[1] * rows),
                             squeeze=False)
    return fig, axes.ravel()


def _write(fig, out: Path, name: str, header: list[str], rows) -> list[Path]:
    """Save the figure as ``out/name.png`` and its data as ``out/name.csv``; both paths."""
    paths = [out / f"{name}.png", out / f"{name}.csv"]
    fig.tight_layout()
    fig.savefig(paths[0], dpi=DPI)
    plt.close(fig)
    write_csv(paths[1], header, rows)
    return paths


def _q(value) -> float | str:
    return "" if value is None else value


def fig4b(points: list[report.CyclePoint], results: report.Results, out: Path) -> list[Path]:
    """v / v_open against tau_u / tau per cycle."""
    gaits = results.gaits
    fig, axes = _panels(len(gaits))
    for ax, gait in zip(axes, gaits):
        for i, rugosity in enumerate(results.rugosities):
            mine = [p for p in points if p.gait == gait and p.rugosity == rugosity]
            if mine:
                ax.plot([p.tau_u_ratio for p in mine], [p.v_over_v_open for p in mine], ".",
                        ms=3, alpha=0.5, color=f"C{i}",
                        label=f"R_g = {rugosity:g} ({len(mine)} cycles)")
        ax.axhline(1.0, color="k", ls="--", lw=1)
        ax.set(xlabel="mean tau_u / tau of the cycle", ylabel="v / v_open", xlim=(0, 1.05),
               title=f"4B: {gait}")
        if any(p.gait == gait for p in points):
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no bag with cycles", ha="center", transform=ax.transAxes)
    return _write(fig, out, "fig4b", ["gait", "rugosity", "N", "trial_id", "cycle",
                                      "tau_u_ratio_mean", "v_over_v_open"],
                  [[p.gait, p.rugosity, p.n_modules, p.trial_id, p.cycle, p.tau_u_ratio,
                    p.v_over_v_open] for p in points])


def _time_row(source: str, key: tuple[str, float, int], distance: float,
              times: report.TransportTimes) -> list:
    gait, rugosity, n = key
    return [source, gait, rugosity, n, distance, times.n, times.reached]\
        + [_q(q.value) for q in (times.median, times.q25, times.q75, times.mean, times.sd)]\
        + [int(q.censored) for q in (times.median, times.q25, times.q75, times.mean, times.sd)]


TIME_HEADER = ["source", "gait", "rugosity", "N", "D", "trials", "reached", "median", "q25",
               "q75", "mean", "sd", "median_is_lower_bound", "q25_is_lower_bound",
               "q75_is_lower_bound", "mean_is_lower_bound", "sd_is_censored"]


def fig4c(results: report.Results, predictions: Predictions, out: Path) -> list[Path]:
    """T_[D] against D for the shortest and longest robot of the first gait."""
    gait, groups = results.gaits[0], results.groups()
    sizes = sorted({min(results.sizes), max(results.sizes)})
    distances = np.array(results.distances)
    fig, axes = _panels(len(results.rugosities))
    rows = []
    for ax, rugosity in zip(axes, results.rugosities):
        for i, n in enumerate(sizes):
            key = (gait, rugosity, n)
            if key not in groups:
                continue
            sim = [report.trial_times(groups[key], d) for d in distances]
            rows += [_time_row("simulation", key, d, t) for d, t in zip(distances, sim)]
            _band(ax, distances, sim, f"C{i}", "-", f"N = {n}: median, IQR ({sim[-1].reached}/"
                  f"{sim[-1].n} reached {distances[-1]:g} m)")
            if key in predictions:
                model = [predictions[key].times(d) for d in distances]
                rows += [_time_row("model", key, d, t) for d, t in zip(distances, model)]
                _band(ax, distances, model, f"C{i}", "--", f"N = {n}: model")
        ax.plot([], [], "^", color="k", mfc="none",
                label="a lower bound (median; small: a quartile)")
        ax.set(xlabel="D (m)", ylabel="T_[D] (gait periods)",
               title=f"4C: {gait}, R_g = {rugosity:g}")
        ax.legend(fontsize=7)
    return _write(fig, out, "fig4c", TIME_HEADER, rows)


def _band(ax, distances, times: list[report.TransportTimes], color: str, style: str,
          label: str) -> None:
    """Median line (hollow markers where it is a lower bound) and the quartile band."""
    median = np.array([np.nan if t.median.value is None else t.median.value for t in times])
    low = np.array([np.nan if t.q25.value is None else t.q25.value for t in times])
    high = np.array([np.nan if t.q75.value is None else t.q75.value for t in times])
    ax.plot(distances, median, style, color=color, label=label)
    if style == "-":
        ax.fill_between(distances, low, high, color=color, alpha=0.15)
    else:
        ax.fill_between(distances, low, high, facecolor="none", hatch="///", edgecolor=color,
                        linewidth=0.0, alpha=0.5)
    bound = np.array([t.median.censored for t in times])
    ax.plot(distances[~bound], median[~bound], "o", color=color, ms=4)
    ax.plot(distances[bound], median[bound], "^", color=color, ms=6, mfc="none")
    # a quartile that censored trials move is a lower bound too: the band's edge says so
    for edge, quartile in ((low, "q25"), (high, "q75")):
        censored = np.array([getattr(t, quartile).censored for t in times])
        ax.plot(distances[censored], edge[censored], "^", color=color, ms=4, mfc="none")


def _box_stats(times: report.TransportTimes) -> dict:
    return {"med": times.median.value, "q1": times.q25.value, "q3": times.q75.value,
            "whislo": times.minimum, "whishi": times.maximum, "fliers": []}


def fig4e(results: report.Results, distance: float, predictions: Predictions,
          out: Path) -> list[Path]:
    """T_[D] box plots per N, one panel per R_g; each gait's box beside the first's."""
    gaits, sizes, groups = results.gaits, results.sizes, results.groups()
    width = 0.8 / (2 * len(gaits))
    fig, axes = _panels(len(results.rugosities))
    rows = []
    for ax, rugosity in zip(axes, results.rugosities):
        for j, gait in enumerate(gaits):
            for x, n in enumerate(sizes):
                key = (gait, rugosity, n)
                if key not in groups:
                    continue
                position = x - 0.4 + width * (2 * j + 0.5)
                trials = groups[key]
                times = report.trial_times(trials, distance)
                rows.append(_time_row("simulation", key, distance, times))
                _box(ax, times, trials, distance, position, width, f"C{j}")
                if key in predictions:
                    model_times = predictions[key].times(distance)
                    rows.append(_time_row("model", key, distance, model_times))
                    ax.bxp([_box_stats(model_times)], positions=[position + width],
                           widths=width * 0.8, showfliers=False, manage_ticks=False,
                           boxprops={"color": f"C{j}", "linestyle": "--"},
                           whiskerprops={"color": f"C{j}", "linestyle": "--"},
                           medianprops={"color": "k", "linestyle": "--"})
            ax.plot([], [], "s", color=f"C{j}",
                    label=f"{gait} (dashed: model)" if predictions else gait)
        ax.plot([], [], "^", color="C3", mfc="none", label="did not reach D (at periods run)")
        ax.set_xticks(range(len(sizes)), [str(n) for n in sizes])
        ax.set(xlabel="N (leg pairs)", ylabel=f"T_[D = {distance * 100:g} cm] (gait periods)",
               title=f"4E: R_g = {rugosity:g}")
        low, high = ax.get_ylim()   # room above the tallest box for its reached/trials label
        ax.set_ylim(low, high + 0.08 * (high - low))
        # below the panel: inside it, wherever it stood, it covered some N's boxes
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2,
                  frameon=False)
    return _write(fig, out, "fig4e", TIME_HEADER, rows)


def _box(ax, times: report.TransportTimes, trials: list[report.Trial], distance: float,
         position: float, width: float, color: str) -> None:
    """One simulated box; not-reached trials also drawn as triangles where censored."""
    ax.bxp([_box_stats(times)], positions=[position], widths=width * 0.8,
           showfliers=False, manage_ticks=False, patch_artist=True,
           boxprops={"facecolor": color, "alpha": 0.5}, medianprops={"color": "k"})
    censored = [t.periods_run for t in trials if t.periods_to[distance] is None]
    ax.plot([position] * len(censored), censored, "^", color="C3", mfc="none", ms=5)
    ax.annotate(f"{times.reached}/{times.n}", (position, times.maximum),
                textcoords="offset points", xytext=(0, 4), ha="center", fontsize=6)


def fig4d(results: report.Results, out: Path) -> list[Path]:
    """Distributions of v / v_open over cycles per N, one panel per R_g."""
    gaits, sizes, groups = results.gaits, results.sizes, results.groups()
    width = 0.8 / len(gaits)
    fig, axes = _panels(len(results.rugosities))
    rows = []
    for ax, rugosity in zip(axes, results.rugosities):
        for j, gait in enumerate(gaits):
            for x, n in enumerate(sizes):
                ratios = report.speed_ratios(groups.get((gait, rugosity, n), []))
                if not len(ratios):
                    continue
                q = np.quantile(ratios, [0.05, 0.25, 0.5, 0.75, 0.95])
                rows.append([gait, rugosity, n, len(ratios), float(ratios.mean()),
                             float(ratios.std(ddof=1)) if len(ratios) > 1 else 0.0, *q])
                parts = ax.violinplot([ratios], positions=[x - 0.4 + width * (j + 0.5)],
                                      widths=width * 0.9, showmedians=True)
                for body in parts["bodies"]:
                    body.set_facecolor(f"C{j}")
                for lines in ("cbars", "cmins", "cmaxes", "cmedians"):
                    parts[lines].set_color(f"C{j}")
            ax.plot([], [], "s", color=f"C{j}", label=gait)
        ax.axhline(1.0, color="k", ls="--", lw=1)
        ax.set_xticks(range(len(sizes)), [str(n) for n in sizes])
        ax.set(xlabel="N (leg pairs)", ylabel="v / v_open per cycle",
               title=f"4D: R_g = {rugosity:g}")
        ax.legend(fontsize=7)
    return _write(fig, out, "fig4d", ["gait", "rugosity", "N", "cycles", "mean", "sd", "q05",
                                      "q25", "median", "q75", "q95"], rows)


#: tau_u / tau at which the S5 CSV gives both CDFs.
S5_GRID = np.round(np.linspace(0.0, 1.0, 51), 4)


def figS5(results: report.Results, losses: dict[tuple[str, float], report.Loss],
          out: Path) -> list[Path]:
    """Empirical CDF of tau_u / tau per R_g against G(u) at b-hat, one panel per gait."""
    fig, axes = _panels(len(results.gaits))
    rows = []
    for ax, gait in zip(axes, results.gaits):
        for i, rugosity in enumerate(results.rugosities):
            loss = losses.get((gait, rugosity))
            if loss is None or loss.rate is None:
                continue
            x, f = stats.ecdf(loss.ratios)
            b = loss.rate.b_hat
            ax.step(np.concatenate(([0.0], x)), np.concatenate(([0.0], f)), where="post",
                    color=f"C{i}", label=f"R_g = {rugosity:g}: {len(x)} bacs")
            ax.plot(S5_GRID, duration_cdf(S5_GRID, b), "--", color=f"C{i}", lw=1,
                    label=f"G, b-hat = {b:.3f}")
            empirical = np.searchsorted(x, S5_GRID, side="right") / len(x)
            model = duration_cdf(S5_GRID, b)
            rows += [[gait, rugosity, float(u), float(e), float(g), b]
                     for u, e, g in zip(S5_GRID, empirical, model)]
        ax.set(xlabel="tau_u / tau", ylabel="cumulative fraction of bacs", xlim=(0, 1.02),
               ylim=(0, 1.02), title=f"S5: {gait}")
        if ax.has_data():
            ax.legend(fontsize=7, loc="lower right")
    return _write(fig, out, "figS5", ["gait", "rugosity", "tau_u_ratio", "empirical_cdf",
                                      "model_G", "b_hat"], rows)


def speed(results: report.Results, out: Path) -> list[Path]:
    """Mean speed across seeds per N and gait, sd as error bars, one panel per R_g."""
    comparisons = report.speed_comparisons(results)
    fig, axes = _panels(len(results.rugosities))
    for ax, rugosity in zip(axes, results.rugosities):
        for j, gait in enumerate(results.gaits):
            mine = [c for c in comparisons if c.gait == gait and c.rugosity == rugosity
                    and c.speeds.mean is not None]
            offset = 0.08 * (j - (len(results.gaits) - 1) / 2)   # the bars side by side
            ax.errorbar([c.n_modules + offset for c in mine], [c.speeds.mean for c in mine],
                        yerr=[c.speeds.sd or 0.0 for c in mine], fmt="o-", capsize=3,
                        color=f"C{j}", label=gait)
        ax.set_xticks(results.sizes)
        ax.set(xlabel="N (leg pairs)", ylabel="mean speed (body lengths per cycle)",
               title=f"speed: R_g = {rugosity:g} (bars: sd across seeds)")
        ax.legend(fontsize=7)
    return _write(fig, out, "speed", report.SPEED_COLUMNS, report.speed_rows(results))
