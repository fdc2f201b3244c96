"""Figure 3E-H of Chong et al. (2023) from the model, each panel as PNG with its data as CSV.

Panels (b = 0.5 for E-G unless set otherwise; tolerances in strides v_open tau):

* E ``fig3e``: distribution of v-hat^[N]_T / v_open at T = 1 for N = 1, 2, 4, 8, 16; the
  mass at 0 (all legs lost, b^N) is given in the legend, the nominal speed (1) dashed and
  the theoretical mean (1 - b^N) C_s / v_open marked per N.
* F ``fig3f``: the 90 % interval and median of D-hat against T for N = 1, 4, 16, with the
  nominal D = v_open tau T and the theoretical mean (1 - b^N) C_s tau T.
* G ``fig3g``: p0, the probability that |D-hat - D| < epsilon at T = 1 (D = one stride),
  against N for epsilon = 0.6 and 0.2 strides, with the theory (1 - b^N)^(k D).
* H ``fig3h``: the minimal N_{epsilon,p0} (p0 = 0.9, D = one stride) against b, numerically
  with its +-2 SE range, and the paper's bound log(1 - p0^(1/(k D))) / log(b).
* ``fig3_mean``: the sample mean of v-hat^[N] against (1 - b^N) C_s, N = 1 .. 16.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mt_robot.common.outputs import naming, write_all_or_none  # noqa: E402
from mt_robot.model import quantities  # noqa: E402
from mt_robot.model.limits import SizeError, check_sizes  # noqa: E402
from mt_robot.model.transport import TransportModel, simulate  # noqa: E402

DPI = 100
SIZE = (5.2, 3.7)
#: How many times ``Fig3Settings.trials`` each panel's runs simulate.
TRIAL_FACTORS = {"E": 10, "F": 1, "G": 5, "H": 2, "mean": 5}


@dataclass(frozen=True)
class Fig3Settings:
    """What the panels simulate; ``trials`` scales every panel's Monte Carlo."""

    b: float = 0.5
    seed: int = 0
    trials: int = 20_000
    legs_e: tuple[int, ...] = (1, 2, 4, 8, 16)
    legs_f: tuple[int, ...] = (1, 4, 16)
    max_periods_f: int = 30
    max_legs_g: int = 24
    tolerances: tuple[float, ...] = (0.6, 0.2)
    p0_h: float = 0.9
    b_grid_h: tuple[float, ...] = tuple(np.round(np.arange(0.05, 0.951, 0.05), 2))
    max_legs_mean: int = 16

    def panel_trials(self, panel: str) -> int:
        """The trials of each run of ``panel``: ``trials`` times its factor."""
        return TRIAL_FACTORS[panel] * self.trials

    def check_runs(self, trials_name: str = "trials") -> None:
        """Raise SizeError if the largest run of a panel would pass a size limit, so that a
        refusal comes before any panel is written; the message names the panel and its
        trials as a multiple of ``trials_name``."""
        runs = {"E": (max(self.legs_e), 1, 1),
                "F": (max(self.legs_f), self.max_periods_f, self.max_periods_f),
                "G": (self.max_legs_g, 1, None),   # D = one stride: T = 1
                "H": (1, 1, None),   # the search caps N at the limits, from N = 1
                "mean": (self.max_legs_mean, 1, 1)}
        for panel, (legs, periods, kept) in runs.items():
            factor = TRIAL_FACTORS[panel]
            trials = trials_name if factor == 1 else f"{factor} x {trials_name}"
            try:
                check_sizes(("N", "T", trials), legs, periods, self.panel_trials(panel), kept)
            except SizeError as error:
                raise SizeError(f"panel {panel}: {error.names}", error.shown,
                                error.allowed) from None


def write_csv(path: Path, header: list[str], rows: list[list]) -> None:
    """Write rows under a header, floats to 10 significant digits (trials.csv keeps every
    digit; a figure's data needs fewer)."""
    with naming(path), open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows([[f"{v:.10g}" if isinstance(v, float) else v for v in row]
                          for row in rows])


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    with naming(path):
        fig.savefig(path, dpi=DPI)
    plt.close(fig)


def panel_e(model: TransportModel, s: Fig3Settings, out: Path) -> list[Path]:
    """Distribution of v / v_open at T = 1 for several N."""
    top = 1.05 * model.profile.maximum / model.gamma / model.v_open
    # a profile that pulls (f < 0 somewhere, a tabulated one) can make a bac go backwards:
    # the bins reach down to its slowest speed, so every nonzero speed is in the histogram
    bottom = min(0.0, 1.05 * model.profile.minimum / model.gamma / model.v_open)
    edges = np.linspace(bottom, max(top, 1.1), 66)
    rows, fig = [], plt.figure(figsize=SIZE)
    ax = fig.gca()
    for i, n in enumerate(s.legs_e):
        ratio = quantities.normalized_speeds(model, s.b, n, 1, s.panel_trials("E"),
                                             s.seed + i)
        zero = float(np.mean(ratio == 0.0))
        density, _ = np.histogram(ratio[ratio != 0.0], bins=edges)
        density = density / (len(ratio) * np.diff(edges))
        rows += [[n, lo, hi, d, zero] for lo, hi, d in zip(edges[:-1], edges[1:], density)]
        line, = ax.step(edges[:-1], density, where="post", label=f"N = {n}, P(0) = {zero:.3g}")
        mean = quantities.theory_mean_speed(model, s.b, n) / model.v_open
        ax.plot([mean], [0.0], marker="^", color=line.get_color(), clip_on=False)
    ax.axvline(1.0, color="k", ls="--", lw=1, label="nominal v_open")
    ax.set(xlabel="v / v_open", ylabel="probability density",
           title=f"E: speed distribution, T = 1, b = {s.b:g}")
    ax.legend(fontsize=7)
    paths = [out / "fig3e.png", out / "fig3e.csv"]
    _save(fig, paths[0])
    write_csv(paths[1], ["N", "bin_low", "bin_high", "density", "p_zero"], rows)
    return paths


def panel_f(model: TransportModel, s: Fig3Settings, out: Path) -> list[Path]:
    """90 % interval of D-hat against T for several N."""
    rows, fig = [], plt.figure(figsize=SIZE)
    ax = fig.gca()
    for i, n in enumerate(s.legs_f):
        d = quantities.displacement_intervals(model, s.b, n, s.max_periods_f,
                                              s.panel_trials("F"), s.seed + i)
        band = ax.fill_between(d["periods"], d["low"], d["high"], alpha=0.25,
                               label=f"N = {n}: 90 % interval")
        color = band.get_facecolor()[0][:3]
        ax.plot(d["periods"], d["theory_mean"], ":", color=color, lw=1.5)
        ax.plot(d["periods"], d["median"], "-", color=color, lw=1)
        rows += [[n, int(t), lo, med, hi, mean, nom, th] for t, lo, med, hi, mean, nom, th in
                 zip(d["periods"], d["low"], d["median"], d["high"], d["mean"], d["nominal"],
                     d["theory_mean"])]
    periods = np.arange(1, s.max_periods_f + 1)
    ax.plot(periods, periods * model.stride, "k--", lw=1, label="nominal v_open tau T")
    ax.plot([], [], "k:", label="theory (1 - b^N) C_s tau T")
    ax.set(xlabel="T (bacs)", ylabel="D-hat (m)", title=f"F: displacement, b = {s.b:g}")
    ax.legend(fontsize=7)
    paths = [out / "fig3f.png", out / "fig3f.csv"]
    _save(fig, paths[0])
    write_csv(paths[1], ["N", "T", "low_5pct", "median", "high_95pct", "mean", "nominal",
                         "theory_mean"], rows)
    return paths


def panel_g(model: TransportModel, s: Fig3Settings, out: Path) -> list[Path]:
    """p0 against N at T = 1."""
    legs = np.arange(1, s.max_legs_g + 1)
    theory = (1.0 - s.b ** legs) ** (model.k * model.stride)
    rows, fig = [], plt.figure(figsize=SIZE)
    ax = fig.gca()
    for eps in s.tolerances:
        p, se = quantities.success_probabilities(model, s.b, s.max_legs_g, model.stride,
                                                 eps * model.stride, s.panel_trials("G"),
                                                 s.seed)
        ax.errorbar(legs, p, yerr=2 * se, fmt="o", ms=3, label=f"Monte Carlo, eps = {eps:g}")
        rows += [[eps, int(n), pn, sn, th] for n, pn, sn, th in zip(legs, p, se, theory)]
    ax.plot(legs, theory, "k-", lw=1, label="theory (1 - b^N)^(kD)")
    ax.set(xlabel="N (leg pairs)", ylabel="p0", ylim=(0, 1.02),
           title=f"G: successful transport, T = 1, b = {s.b:g}")
    ax.legend(fontsize=7, loc="lower right")
    paths = [out / "fig3g.png", out / "fig3g.csv"]
    _save(fig, paths[0])
    write_csv(paths[1], ["tolerance_strides", "N", "p0_hat", "standard_error",
                         "theory"], rows)
    return paths


def panel_h(model: TransportModel, s: Fig3Settings, out: Path) -> list[Path]:
    """Minimal N against b, numerically and by the bound."""
    rows, fig = [], plt.figure(figsize=SIZE)
    ax = fig.gca()
    grid = np.asarray(s.b_grid_h)
    for eps in s.tolerances:
        tolerance = eps * model.stride
        premise = quantities.bound_premise(model, model.stride, tolerance)
        found = [quantities.minimal_legs(model, b, model.stride, tolerance, s.p0_h,
                                         s.panel_trials("H"), s.seed) for b in grid]
        legs = np.array([np.nan if m.legs is None else m.legs for m in found], dtype=float)
        low = np.array([np.nan if m.low is None else m.low for m in found], dtype=float)
        high = np.array([np.nan if m.high is None else m.high for m in found], dtype=float)
        ax.errorbar(grid, legs, yerr=[legs - low, high - legs], fmt="o", ms=3, capsize=2,
                    label=f"Monte Carlo, eps = {eps:g}"
                          f" (premise {'holds' if premise.holds else 'fails'})")
        for b, m in zip(grid, found):
            bound = quantities.legs_bound(s.p0_h, b, model.k * model.stride)
            rows.append([eps, float(b), m.legs, m.low, m.high, m.p_hat, m.standard_error,
                         bound, quantities.bound_legs(bound), premise.holds])
    fine = np.linspace(grid.min(), grid.max(), 200)
    ax.plot(fine, [quantities.legs_bound(s.p0_h, b, model.k * model.stride) for b in fine],
            "k-", lw=1, label="bound log(1 - p0^(1/kD)) / log b")
    ax.set(xlabel="b", ylabel="N_{eps,p0} (leg pairs)",
           title=f"H: minimal leg pairs, p0 = {s.p0_h:g}, D = 1 stride")
    ax.legend(fontsize=7)
    paths = [out / "fig3h.png", out / "fig3h.csv"]
    _save(fig, paths[0])
    write_csv(paths[1], ["tolerance_strides", "b", "minimal_legs", "range_low", "range_high",
                         "p0_hat", "standard_error", "bound", "bound_legs", "premise_holds"],
              rows)
    return paths


def panel_mean(model: TransportModel, s: Fig3Settings, out: Path) -> list[Path]:
    """Sample mean of v-hat^[N] against (1 - b^N) C_s."""
    legs = np.arange(1, s.max_legs_mean + 1)
    rows = []
    for n in legs:
        v = simulate(model, s.b, int(n), 1, s.panel_trials("mean"), s.seed + int(n))
        se = v.std(ddof=1) / np.sqrt(len(v))
        rows.append([int(n), float(v.mean()), float(se),
                     quantities.theory_mean_speed(model, s.b, int(n))])
    data = np.array(rows, dtype=float)
    fig = plt.figure(figsize=SIZE)
    ax = fig.gca()
    ax.errorbar(legs, data[:, 1] / model.v_open, yerr=3 * data[:, 2] / model.v_open, fmt="o",
                ms=3, label="Monte Carlo mean +- 3 SE")
    ax.plot(legs, data[:, 3] / model.v_open, "k-", lw=1, label="(1 - b^N) C_s")
    ax.set(xlabel="N (leg pairs)", ylabel="<v-hat> / v_open",
           title=f"mean speed, T = 1, b = {s.b:g}")
    ax.legend(fontsize=7, loc="lower right")
    paths = [out / "fig3_mean.png", out / "fig3_mean.csv"]
    _save(fig, paths[0])
    write_csv(paths[1], ["N", "mean", "standard_error", "theory_mean"], rows)
    return paths


PANELS = {"E": panel_e, "F": panel_f, "G": panel_g, "H": panel_h, "mean": panel_mean}


def write_fig3(out_dir, model: TransportModel | None = None,
               settings: Fig3Settings | None = None) -> list[Path]:
    """Write every panel's PNG and CSV into ``out_dir`` (created); return the paths. Sizes
    past the limits raise SizeError before anything is written.

    All or nothing (:func:`~mt_robot.common.outputs.write_all_or_none`): a failure
    (OSError, whose ``filename`` is then the file of ``out_dir`` that cannot be written, or
    a failing panel) leaves ``out_dir`` as it was, not with some panels new and some old.
    """
    model = TransportModel() if model is None else model
    settings = Fig3Settings() if settings is None else settings
    settings.check_runs()
    out = Path(out_dir)
    made_for_it = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    return write_all_or_none(out, lambda folder: [
        path for panel in PANELS.values() for path in panel(model, settings, folder)],
        made_for_it=made_for_it)
