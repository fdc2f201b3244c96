"""The Monte Carlo matter-transport model (Chong et al., Science 2023, eqs. 1 and 2).

Time is split into bacs of duration tau. In every bac each of the N modules (leg pairs)
touches the ground late by c1 ~ U(0, tau) and stays in contact for tau_u, drawn from
G(tau_u) = (1 - b) tau_u / tau + b on [0, tau]: lost (tau_u = 0) with probability b, else
uniform on [0, tau]. A contact that outlasts its bac (c1 + tau_u > tau) carries on into the
next one, where the periodic thrust profile f repeats. Its impulse is
f_u = integral of f from c1 to c1 + tau_u, and in bac i the body moves at

    v-hat_i = (1 / gamma) sign(sum_j tau_u^ij) (sum_j f_u^ij) / (sum_j tau_u^ij)     (eq. 2)

(with N = 1 this is the single-module speed gamma^-1 sign(tau_u) f_u / tau_u). Averaging over
T bacs gives v-hat^[N]_T = (1 / T) sum_i v-hat_i (eq. 1 is N = 1) and the displacement
D-hat = T tau v-hat^[N]_T.

Random numbers: every call takes a seed; trials are simulated in blocks of
``block_trials(N, T)`` trials, block b drawing from its own stream
``SeedSequence(seed).spawn(...)[b]``. The same seed and arguments give the same numbers,
and a block never holds more than about ``BLOCK_ELEMENTS`` contacts, or one trial's N x T
when that is more (at most ``limits.MAX_TRIAL_CONTACTS``), whatever the number of trials.
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from mt_robot.common.checks import NOISE, POSITIVE, POSITIVE_INT, SEED
from mt_robot.model.limits import DRAG, DURATION, SPEED, check_sizes
from mt_robot.model.profiles import RaisedParabola
from mt_robot.model.workspace import Workspace

#: contacts (legs x trials x bacs) simulated at once; sized for the CPU cache.
BLOCK_ELEMENTS = 1 << 17


@dataclass(frozen=True)
class TransportModel:
    """A robot as the model sees it: thrust profile, drag, bac duration, nominal speed.

    ``profile`` is the thrust f over a bac (see :mod:`mt_robot.model.profiles`), ``gamma`` the
    drag coefficient (N s / m), ``tau`` the bac duration (s). ``v_open`` (m/s) is the speed
    the robot is meant to walk at; it defaults to the model's own nominal speed
    C_s = mean(f) / gamma and may instead come from the simulator's calibration. Given
    constants lie within the scale of :mod:`mt_robot.model.limits`.
    """

    profile: object = field(default_factory=RaisedParabola)
    gamma: float = 1.0
    tau: float = 1.0
    v_open: float | None = None

    def __post_init__(self) -> None:
        DRAG.check("gamma", self.gamma)
        DURATION.check("tau", self.tau)
        if self.v_open is None:
            # C_s is checked too: a profile need not be one of mt_robot.model.profiles
            object.__setattr__(self, "v_open", POSITIVE.check("v_open", self.c_s))
        else:
            SPEED.check("v_open", self.v_open)

    @property
    def c_s(self) -> float:
        """C_s = mean(f) / gamma: the mean speed of a bac in which any leg touches down."""
        return self.profile.mean / self.gamma

    @property
    def stride(self) -> float:
        """v_open tau: the nominal distance covered per bac (m)."""
        return self.v_open * self.tau

    @property
    def k(self) -> float:
        """Bacs per metre of the nominal gait, k = 1 / (v_open tau), as in the bound."""
        return 1.0 / self.stride

    def describe(self) -> str:
        """One line naming the profile and the constants."""
        return (f"{self.profile.describe()}; gamma = {self.gamma:g} N s/m, tau = {self.tau:g} s, "
                f"v_open = {self.v_open:.6g} m/s, C_s = {self.c_s:.6g} m/s")

    def as_dict(self) -> dict:
        """The model's constants, for JSON output."""
        return {"profile": self.profile.describe(), "gamma": self.gamma, "tau": self.tau,
                "v_open": self.v_open, "c_s": self.c_s, "stride": self.stride, "k": self.k}


def block_trials(n_legs: int, n_periods: int) -> int:
    """How many trials one block holds for N legs and T bacs (at least one)."""
    return max(1, BLOCK_ELEMENTS // (n_legs * n_periods))


def iter_blocks(n_trials: int, n_legs: int, n_periods: int,
                seed: int) -> Iterator[tuple[slice, np.random.Generator]]:
    """Yield (trial slice, generator) for each block of trials, each block its own stream."""
    size = block_trials(n_legs, n_periods)
    starts = range(0, n_trials, size)
    children = np.random.SeedSequence(seed).spawn(len(starts))
    for first, child in zip(starts, children):
        yield slice(first, min(first + size, n_trials)), np.random.Generator(np.random.SFC64(child))


def duration_cdf(u: np.ndarray, b: float) -> np.ndarray:
    """G, the distribution of u = tau_u / tau: ``G(u) = (1 - b) u + b`` on [0, 1] (0 below,
    1 above); the atom b at 0 is the lost contacts. :func:`draw_contacts` draws from it."""
    u = np.asarray(u, dtype=float)
    return np.where(u < 0, 0.0, np.where(u >= 1, 1.0, (1.0 - b) * u + b))


def draw_contacts(rng: np.random.Generator, b: float, shape: tuple[int, ...],
                  work: Workspace | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Draw (c1 / tau, tau_u / tau) for contacts of the given shape, as float32.

    tau_u / tau is G's inverse applied to a uniform u: 0 when u <= b (contact lost), else
    (u - b) / (1 - b), uniform on (0, 1). c1 / tau is uniform on [0, 1). Both uniforms take
    the top 23 bits of one 32-bit word of the generator's stream (half a 64-bit draw each):
    the words become the mantissa of a float32 in [1, 2), minus 1.
    """
    work = Workspace() if work is None else work
    size = int(np.prod(shape))
    words = rng.bit_generator.random_raw(size).view(np.uint32)
    words >>= 9
    words |= np.uint32(0x3F800000)
    uniforms = words.view(np.float32)
    uniforms -= 1.0
    duration, start = uniforms[:size].reshape(shape), uniforms[size:].reshape(shape)
    # Lost when u <= b: G(0) = b, so G's inverse inf {x : G(x) >= u} is 0 for every u <= b
    # (and (u - b) / (1 - b) is 0 at u = b too); P(u <= b) = b for a uniform u.
    duration -= b
    # max(u - b, 0) as (d + |d|) / 2: numpy's maximum against a scalar is several times
    # slower than these vectorized passes
    duration += np.abs(duration, out=work.get("magnitude", shape))
    duration *= 0.5 / (1.0 - b)
    return start, duration


def contact_sums(profile, start: np.ndarray, duration: np.ndarray, nested: bool = False,
                 work: Workspace | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Sum contact durations and impulses over the legs (axis 0), in phase units.

    Returns (sum_j tau_u^ij / tau, sum_j f_u^ij / tau). With ``nested`` the sums are
    cumulative over the legs: entry n - 1 holds the sums of the first n legs, which is a
    robot of n legs (the legs being independent and alike).
    """
    work = Workspace() if work is None else work
    impulse = profile.window_integral(start, duration, work=work)
    if not nested:
        return duration.sum(axis=0), impulse.sum(axis=0)
    return (np.cumsum(duration, axis=0, out=work.get("sum_duration", duration.shape)),
            np.cumsum(impulse, axis=0, out=work.get("sum_impulse", impulse.shape,
                                                    impulse.dtype)))


def bac_speeds(gamma: float, sum_duration: np.ndarray, sum_impulse: np.ndarray) -> np.ndarray:
    """Eq. 2's summand: v-hat_i = gamma^-1 sign(sum tau_u) (sum f_u) / (sum tau_u), float64."""
    speed = np.zeros(sum_duration.shape)
    np.divide(sum_impulse, sum_duration, out=speed, where=sum_duration > 0.0)
    speed /= gamma
    return speed


def check_inputs(b: float, n_legs: int, n_periods: int, n_trials: int, seed: int,
                 kept_per_trial: int | None = None) -> None:
    """Raise ValueError naming the first input outside its allowed range or past a size
    limit (:func:`~mt_robot.model.limits.check_sizes`)."""
    NOISE.check("b", b)
    POSITIVE_INT.check("n_legs", n_legs)
    POSITIVE_INT.check("n_periods", n_periods)
    POSITIVE_INT.check("n_trials", n_trials)
    SEED.check("seed", seed)
    check_sizes(("n_legs", "n_periods", "n_trials"), n_legs, n_periods, n_trials,
                kept_per_trial)


def default_workers() -> int:
    """Threads used to simulate blocks: the machine's cores (numpy releases the GIL)."""
    return os.cpu_count() or 1


def map_blocks(model: TransportModel, b: float, n_legs: int, n_periods: int, n_trials: int,
               seed: int, reduce: Callable[[np.ndarray], np.ndarray], nested: bool = False,
               workers: int | None = None, kept_per_trial: int | None = None,
               progress: Callable[[int], None] | None = None
               ) -> Iterator[tuple[slice, np.ndarray]]:
    """Check the inputs, then iterate over (trial slice, reduce(bac speeds)) in block order.

    The bac speeds of a block have shape (trials, T), or (N, trials, T) with ``nested``
    (entry n - 1 for a robot of n legs); ``reduce`` maps them to what the caller keeps
    (``kept_per_trial`` values per trial, for the size check). Blocks run on ``workers``
    threads; the numbers do not depend on how many. ``progress`` is called with the number
    of trials of each finished block.
    """
    check_inputs(b, n_legs, n_periods, n_trials, seed, kept_per_trial)
    workers = default_workers() if workers is None else workers
    POSITIVE_INT.check("workers", workers)
    local = threading.local()

    def one_block(block: tuple[slice, np.random.Generator]) -> tuple[slice, np.ndarray]:
        trials, rng = block
        work = local.__dict__.setdefault("work", Workspace())
        shape = (n_legs, trials.stop - trials.start, n_periods)
        start, duration = draw_contacts(rng, b, shape, work)
        sums = contact_sums(model.profile, start, duration, nested=nested, work=work)
        result = reduce(bac_speeds(model.gamma, *sums))
        if progress is not None:
            progress(trials.stop - trials.start)
        return trials, result

    return _run(one_block, iter_blocks(n_trials, n_legs, n_periods, seed), workers)


def _run(function, blocks, workers: int) -> Iterator:
    """map(function, blocks), on a thread pool when workers > 1, results in order."""
    if workers == 1:
        yield from map(function, blocks)
        return
    with ThreadPoolExecutor(max_workers=workers) as pool:
        yield from pool.map(function, blocks)


def simulate(model: TransportModel, b: float, n_legs: int, n_periods: int, n_trials: int,
             seed: int = 0, workers: int | None = None,
             progress: Callable[[int], None] | None = None) -> np.ndarray:
    """v-hat^[N]_T for each of ``n_trials`` independent trials (m/s), shape (n_trials,);
    ``progress`` as for :func:`map_blocks`."""
    blocks = map_blocks(model, b, n_legs, n_periods, n_trials, seed,
                        lambda speeds: speeds.mean(axis=-1), workers=workers,
                        kept_per_trial=1, progress=progress)
    out = np.empty(n_trials)
    for trials, mean in blocks:
        out[trials] = mean
    return out


def simulate_bacs(model: TransportModel, b: float, n_legs: int, n_periods: int,
                  n_trials: int, seed: int = 0, workers: int | None = None) -> np.ndarray:
    """The bac speeds v-hat_i of each trial (m/s), shape (n_trials, T)."""
    blocks = map_blocks(model, b, n_legs, n_periods, n_trials, seed, lambda speeds: speeds,
                        workers=workers, kept_per_trial=n_periods)
    out = np.empty((n_trials, n_periods))
    for trials, speeds in blocks:
        out[trials] = speeds
    return out
