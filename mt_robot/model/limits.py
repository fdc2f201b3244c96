"""The transport model's size limits (docs/model.md, "Limits"): runs past them are refused
before anything is simulated, naming the inputs as the caller calls them.

Memory: the contacts of one trial are simulated together, about 40 bytes each, and simulate
keeps one number per trial (per bac for the bac-level runs). Time: about 10^8 contacts per
second here.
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


def check_sizes(names: tuple[str, str, str], n_legs: int, n_periods: int, n_trials: int,
                kept_per_trial: int | None = 1) -> None:
    """Raise ValueError, naming the inputs as ``names`` (legs, periods, trials), when a run
    would pass a size limit; ``kept_per_trial`` values are kept per trial (None: none)."""
    legs, periods, trials = names
    LEG_PAIRS.check(legs, n_legs)
    if n_legs * n_periods > MAX_TRIAL_CONTACTS:
        raise _refused(f"{legs} x {periods}", f"{n_legs} x {n_periods}",
                       f"at most {MAX_TRIAL_CONTACTS:,} contacts in one trial")
    if kept_per_trial is not None and n_trials * kept_per_trial > MAX_KEPT_VALUES:
        what = trials if kept_per_trial == 1 else f"{trials} x {periods}"
        raise _refused(what, f"{n_trials * kept_per_trial}",
                       f"at most {MAX_KEPT_VALUES:,} values kept by one run")
    if n_legs * n_periods * n_trials > MAX_RUN_CONTACTS:
        raise _refused(f"{legs} x {periods} x {trials}", f"{n_legs * n_periods * n_trials:.3g}",
                       f"at most {MAX_RUN_CONTACTS:.0e} contacts in one run (about 3 hours)")


def _refused(names: str, shown: str, allowed: str) -> ValueError:
    """The vocabulary's refusal of a product of inputs (``--n x --t = 3 x 10 ...``)."""
    return ValueError(f"{names} = {checks.refusal(shown, allowed)}")
