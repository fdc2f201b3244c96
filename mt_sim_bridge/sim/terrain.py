"""Rugose block terrain (pure: numpy only, no pybullet, no rclpy).

The laboratory terrain of Chong et al. (Science 2023) is a grid of square blocks of side
``L`` whose heights are independent random numbers; its rugosity is

    R_g = std(block heights) / L,

so ``R_g = 0`` is flat ground and the paper tests 0, 0.17 and 0.32. The paper does not give
the height distribution, so it is selectable here:

* ``uniform`` (default): heights uniform on ``[-sqrt(3) R_g L, +sqrt(3) R_g L]``. Bounded, as
  real blocks are: at ``R_g = 0.32`` and ``L = 10 cm`` the tallest block stands 5.5 cm above
  the mean level and the deepest 5.5 cm below it.
* ``normal``: heights normal with mean 0 and standard deviation ``R_g L`` (unbounded).

Heights are measured from the mean level ``z = 0``. A rectangular *start pad* of blocks at
height 0 holds the robot at the start of a trial; every block that overlaps it is flat.
Heights are drawn for every block, in row-major order (x index, then y index), before the
pad is flattened, so moving the pad never changes the other blocks.

A terrain is saved as JSON (its spec and every height, with Python's round-trip float
formatting) so a trial can be replayed exactly, independent of the random generator.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mt_robot.common import checks
from mt_robot.common.checks import Rule
from mt_robot.contract.paramfile import ConfigError, NotText, SettingError, read_text

DISTRIBUTIONS = ("uniform", "normal")
FILE_FORMAT = "matter_transport.terrain"
FILE_VERSION = 1

#: A rectangle (x_min, x_max, y_min, y_max), shown and tested as a list.
BOX = Rule("[x_min, x_max, y_min, y_max] with x_min < x_max and y_min < y_max",
           lambda box: len(box) == 4 and all(checks.is_number(v) for v in box)
           and box[0] < box[1] and box[2] < box[3])
#: A rectangle the robot's start point lies in.
AROUND_START = Rule("a rectangle containing the start point (0, 0)",
                    lambda box: box[0] < 0.0 < box[1] and box[2] < 0.0 < box[3])


@dataclass(frozen=True)
class TerrainSpec:
    """Everything that determines a terrain. Lengths in metres.

    ``extent`` and ``pad`` are rectangles ``(x_min, x_max, y_min, y_max)`` in the world
    frame; the robot's head starts at the origin heading +x, so the default leaves 4.8 m of
    terrain ahead of it (20 gait cycles of N = 8 at 0.2 body lengths per cycle need 3.5 m)
    and a pad long enough for a body of up to 12 modules.
    """

    rugosity: float = 0.0
    block_size: float = 0.10
    distribution: str = "uniform"
    seed: int = 0
    extent: tuple[float, float, float, float] = (-1.3, 4.8, -0.8, 0.8)
    pad: tuple[float, float, float, float] = (-1.3, 0.2, -0.3, 0.3)

    def __post_init__(self) -> None:
        # Normalise sequences (from JSON or ROS parameters) to tuples of floats.
        object.__setattr__(self, "extent", tuple(float(v) for v in self.extent))
        object.__setattr__(self, "pad", tuple(float(v) for v in self.pad))
        # R_g = -0.0 passes ">= 0" but is flat ground: as +0.0 it draws the same heights,
        # where rng.uniform(+0.0, -0.0) and rng.normal(0.0, -0.0) refuse their ranges
        if checks.is_number(self.rugosity) and self.rugosity == 0:
            object.__setattr__(self, "rugosity", 0.0)

    def validate(self) -> "TerrainSpec":
        """Return ``self`` or raise :class:`SettingError` naming the field, value and rule."""
        checks.NON_NEGATIVE.check("rugosity", self.rugosity, SettingError)
        checks.number(0, open_low=True, unit="m").check("block_size", self.block_size,
                                                        SettingError)
        checks.one_of(DISTRIBUTIONS).check("distribution", self.distribution, SettingError)
        checks.SEED.check("seed", self.seed, SettingError)
        extent, pad = list(self.extent), list(self.pad)
        for name, box in (("extent", extent), ("pad", pad)):
            BOX.check(name, box, SettingError)
        AROUND_START.check("extent", extent, SettingError)
        Rule(f"inside extent {extent}", lambda box: box[0] >= extent[0] and box[1] <= extent[1]
             and box[2] >= extent[2] and box[3] <= extent[3]).check("pad", pad, SettingError)
        AROUND_START.check("pad", pad, SettingError)
        return self

    @property
    def shape(self) -> tuple[int, int]:
        """Number of blocks along x and y (the extent rounded up to whole blocks)."""
        x0, x1, y0, y1 = self.extent
        return (math.ceil((x1 - x0) / self.block_size - 1e-9),
                math.ceil((y1 - y0) / self.block_size - 1e-9))


class Terrain:
    """A grid of blocks: ``heights[i, j]`` is the top of the block whose lower corner is
    ``(x_min + i L, y_min + j L)``. Build one with :meth:`generate` or :meth:`load`."""

    def __init__(self, spec: TerrainSpec, heights: np.ndarray):
        spec.validate()
        heights = np.asarray(heights, dtype=float)
        if heights.shape != spec.shape or not np.all(np.isfinite(heights)):
            raise ConfigError(f"terrain heights: shape {heights.shape} with finite values "
                              f"expected {spec.shape}")
        self.spec = spec
        self.heights = heights
        self.heights.setflags(write=False)

    @classmethod
    def generate(cls, spec: TerrainSpec) -> "Terrain":
        """Draw the block heights of ``spec`` (same spec, same heights)."""
        spec.validate()
        rng = np.random.Generator(np.random.PCG64(spec.seed))
        sigma = spec.rugosity * spec.block_size
        if spec.distribution == "uniform":
            half_width = math.sqrt(3.0) * sigma
            heights = rng.uniform(-half_width, half_width, size=spec.shape)
        else:
            heights = rng.normal(0.0, sigma, size=spec.shape)
        heights[cls._pad_mask(spec)] = 0.0
        return cls(spec, heights)

    @staticmethod
    def _pad_mask(spec: TerrainSpec) -> np.ndarray:
        """True for every block that overlaps the start pad."""
        nx, ny = spec.shape
        x0, _, y0, _ = spec.extent
        px0, px1, py0, py1 = spec.pad
        size = spec.block_size
        # A block overlaps the pad when they share more than a rounding error: the block
        # edges are sums of floats (-1.3 + 15 * 0.1 = 0.19999999999999996), so a block
        # that only touches the pad's edge must not count.
        tolerance = 1e-9 * size
        lo_x = x0 + size * np.arange(nx)
        lo_y = y0 + size * np.arange(ny)
        in_x = (lo_x < px1 - tolerance) & (lo_x + size > px0 + tolerance)
        in_y = (lo_y < py1 - tolerance) & (lo_y + size > py0 + tolerance)
        return in_x[:, None] & in_y[None, :]

    @property
    def pad_mask(self) -> np.ndarray:
        """Boolean array over the blocks: True on the flat start pad."""
        return self._pad_mask(self.spec)

    def block_centres(self) -> np.ndarray:
        """``(n_blocks, 3)`` array of the centre of each block's top face, row-major."""
        nx, ny = self.spec.shape
        size = self.spec.block_size
        xs = self.spec.extent[0] + size * (np.arange(nx) + 0.5)
        ys = self.spec.extent[2] + size * (np.arange(ny) + 0.5)
        grid_x, grid_y = np.meshgrid(xs, ys, indexing="ij")
        return np.column_stack([grid_x.ravel(), grid_y.ravel(), self.heights.ravel()])

    def height_at(self, x: float, y: float) -> float:
        """Top of the block under ``(x, y)``; ValueError outside the extent."""
        x0, x1, y0, y1 = self.spec.extent
        nx, ny = self.spec.shape
        i = math.floor((x - x0) / self.spec.block_size)
        j = math.floor((y - y0) / self.spec.block_size)
        if not (0 <= i < nx and 0 <= j < ny):
            raise ValueError(f"({x}, {y}) is outside the terrain extent {list(self.spec.extent)}")
        return float(self.heights[i, j])

    def measured_rugosity(self) -> float:
        """Sample standard deviation of the heights off the pad, divided by ``L``."""
        off_pad = self.heights[~self.pad_mask]
        if off_pad.size < 2:
            return 0.0
        return float(np.std(off_pad, ddof=1) / self.spec.block_size)

    def settings(self) -> dict:
        """The spec as a JSON-ready dict (what ``sim_settings`` publishes)."""
        spec = asdict(self.spec)
        spec["extent"], spec["pad"] = list(self.spec.extent), list(self.spec.pad)
        return spec

    def to_json(self) -> str:
        """The terrain as a JSON document: format tag, spec and every block height."""
        return json.dumps({"format": FILE_FORMAT, "version": FILE_VERSION,
                           "spec": self.settings(), "heights": self.heights.tolist()})

    @classmethod
    def from_json(cls, text: str, where: str = "terrain") -> "Terrain":
        """Inverse of :meth:`to_json`; ConfigError names ``where`` and what is wrong."""
        try:
            document = json.loads(text)
        except json.JSONDecodeError as err:
            raise ConfigError(f"{where}: not valid JSON: {err}") from err
        if not isinstance(document, dict) or document.get("format") != FILE_FORMAT \
                or document.get("version") != FILE_VERSION:
            raise ConfigError(f"{where}: not a {FILE_FORMAT} version {FILE_VERSION} file")
        try:
            spec = TerrainSpec(**document["spec"])
            return cls(spec, np.array(document["heights"], dtype=float))
        except (KeyError, TypeError, ValueError) as err:
            raise ConfigError(f"{where}: invalid terrain: {err}") from err

    def save(self, path: str | Path) -> None:
        """Write the terrain to ``path`` (JSON)."""
        Path(path).write_text(self.to_json(), encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> "Terrain":
        """Read a terrain written by :meth:`save`."""
        try:
            text = read_text(path)
        except OSError as err:
            raise ConfigError(f"terrain_file: cannot read {path}: {err.strerror}") from err
        except NotText as err:
            raise ConfigError(f"terrain_file: {path} is {err}") from None
        return cls.from_json(text, f"terrain_file {path}")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Terrain) and self.spec == other.spec \
            and np.array_equal(self.heights, other.heights)

    __hash__ = None
