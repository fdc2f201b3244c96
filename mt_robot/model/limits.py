"""The transport model's limits (docs/model.md, "Limits"): runs past its size limits are
refused before anything is simulated, naming the inputs as the caller calls them, and its
dimensional inputs are kept within a scale at which its arithmetic neither overflows nor
underflows.

Memory: the contacts of one trial are simulated together, about 40 bytes each, and simulate
keeps one number per trial (per bac for the bac-level runs). Time: about 10^8 contacts per
second here.

Scale: gamma, tau, v_open, distances, tolerances and thrusts lie from ``SMALLEST`` to
``LARGEST`` in their SI units (a thrust sample from -LARGEST to LARGEST, 0 included). The
tightest bound is float32: the raised parabola's impulses are summed over up to 4096 legs
in float32, which holds 3.4e38 and keeps full precision down to 1.2e-38 (a thrust of 1e30 sums
to below 1e34; one of 1e-30 over the shortest drawn contact, 2^-23 of a bac, is 1e-37).
Everything after that is float64, and every result is a product or quotient of at most
four such inputs (a squared speed for a spread, k D = D / (v_open tau)) times counts below
10^14: within about 10^+-134, far inside float64's 10^+-308, so no value overflows to
infinity, none underflows to zero and k = 1 / (v_open tau) stays finite.
"""
from __future__ import annotations

from mt_robot.common import checks

#: Most leg pairs N of a simulated robot (and of plan's search).
MAX_LEGS = 4096
#: The leg pairs N a run may have.
LEG_PAIRS = checks.integer(1, MAX_LEGS)
#: Most contacts N x T of one trial (170 MB of working arrays).
MAX_TRIAL_CONTACTS = 1 << 22
#: Most values a run keeps: trials (simulate) or trials x T (the bac-level runs), 8 bytes each.
MAX_KEPT_VALUES = 10**7
#: Most contacts N x T x trials of one run (about 3 hours here).
MAX_RUN_CONTACTS = 10**12
#: The scale of a dimensional input in its SI unit (see the module's docstring).
SMALLEST, LARGEST = 1e-30, 1e30


def dimensional(unit: str) -> checks.Rule:
    """A dimensional input in ``unit``: a number from SMALLEST to LARGEST."""
    return checks.number(SMALLEST, LARGEST, unit=unit)


#: Drag coefficient gamma.
DRAG = dimensional("N s/m")
#: Bac duration tau.
DURATION = dimensional("s")
#: Speed v_open.
SPEED = dimensional("m/s")
#: Distance D and tolerance epsilon.
LENGTH = dimensional("m")
#: Mean thrust of a profile.
THRUST = dimensional("N")
#: One sample of a tabulated thrust profile (pulls and zero allowed).
THRUST_SAMPLE = checks.number(-LARGEST, LARGEST, unit="N")


class SizeError(ValueError):
    """A run would pass a size limit: ``<names> = <shown> is not allowed; expected
    <allowed>``, the inputs named as the caller calls them (``--n x --t = 3 x 10 ...``);
    ``names``, ``shown`` and ``allowed`` are kept so a caller can say where the run is."""

    def __init__(self, names: str, shown: str, allowed: str):
        super().__init__(f"{names} = {checks.refusal(shown, allowed)}")
        self.names, self.shown, self.allowed = names, shown, allowed


def check_legs(name: str, n_legs: int) -> None:
    """Raise SizeError unless ``n_legs`` (the input ``name``) is a number of leg pairs a run
    may have."""
    if not LEG_PAIRS.test(n_legs):
        raise SizeError(name, repr(n_legs), LEG_PAIRS.allowed)


def check_sizes(names: tuple[str, str, str], n_legs: int, n_periods: int, n_trials: int,
                kept_per_trial: int | None = 1) -> None:
    """Raise SizeError, naming the inputs as ``names`` (legs, periods, trials), when a run
    would pass a size limit; ``kept_per_trial`` values are kept per trial (None: none)."""
    legs, periods, trials = names
    check_legs(legs, n_legs)
    if n_legs * n_periods > MAX_TRIAL_CONTACTS:
        raise SizeError(f"{legs} x {periods}", f"{n_legs} x {n_periods}",
                        f"at most {MAX_TRIAL_CONTACTS:,} contacts in one trial")
    if kept_per_trial is not None and n_trials * kept_per_trial > MAX_KEPT_VALUES:
        what = trials if kept_per_trial == 1 else f"{trials} x {periods}"
        raise SizeError(what, f"{n_trials * kept_per_trial}",
                        f"at most {MAX_KEPT_VALUES:,} values kept by one run")
    if n_legs * n_periods * n_trials > MAX_RUN_CONTACTS:
        raise SizeError(f"{legs} x {periods} x {trials}", f"{n_legs * n_periods * n_trials:.3g}",
                        f"at most {MAX_RUN_CONTACTS:.0e} contacts in one run (about 3 hours)")
