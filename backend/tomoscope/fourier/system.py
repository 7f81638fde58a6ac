"""The AO system model: telescope, wavefront sensors, guide-star asterism, DM and noise.

Defaults (docs/design.md#reference-system) are the system of Farley et al. (2019, MNRAS 488, 213):
a 39.3 m telescope, 0.5 m Shack-Hartmann subapertures and DM pitch, one DM at the ground, six
sodium LGS at 90 km evenly spaced on a circle of *diameter* Θ, L0 = 25 m, 1 rad² of WFS noise
per subaperture at 589 nm, science on axis at 500 nm.

The propagated noise is open loop by default: the reconstructor's noise error, as one
measurement gives it. ``noise_loop_delay_frames`` switches to the closed-loop convention of
TipTop/P3 (:func:`p3_noise_gain`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

ARCMIN = math.pi / (180.0 * 60.0)
MAX_ASTERISM_ARCMIN = 10.0
"""Largest asterism diameter the infinite-aperture Fourier model is trusted for on an ELT."""
MAX_GUIDE_STARS = 24
MAX_LOOP_DELAY_FRAMES = 100.0


def p3_noise_gain(loop_delay_frames: float | None) -> float:
    """Factor on the propagated noise *variance*: 1 in open loop (``None``), else P3's.

    P3 (``p3.aoSystem.fourierModel.noisePSD``, the tomographic case that TipTop runs) multiplies
    the noise PSD behind the tomographic reconstructor by ``min(0.8, 0.4 + 0.1333 d)²`` for a
    loop delay of d frames (``[RTC] LoopDelaySteps_HO``): the noise transfer of an integrator of
    gain 0.5, whose rms factor grows from 0.4 at no delay to 0.8 from 3 frames on. The
    reconstructor itself is built with the noise as measured (P3's ``Wn``), so only the reported
    noise changes. d = 2 (TipTop's default) gives 0.6666² = 0.444 (rms factor 0.667).
    """
    if loop_delay_frames is None:
        return 1.0
    return min(0.8, 0.4 + 0.1333 * float(loop_delay_frames)) ** 2


class SystemConfigError(ValueError):
    """A system parameter is missing, of the wrong type or outside the model's valid range.

    ``field`` names the offending parameter.
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field


@dataclass(frozen=True)
class SystemConfig:
    """Parameters of the laser-tomography AO system (SI units unless the name says otherwise).

    Attributes
    ----------
    telescope_diameter_m : aperture diameter D; enters through the piston filter.
    subaperture_m : projected Shack-Hartmann subaperture size d.
    dm_pitch_m : projected DM actuator pitch; the controlled domain is |fx|, |fy| < 1/(2 pitch).
    n_lgs : number of guide stars K, evenly spaced on a circle, the first on the x axis.
    asterism_diameter_arcmin : diameter Θ of that circle (the radius is Θ/2).
    lgs_altitude_m : sodium-layer altitude H at zenith, or ``None`` for natural guide stars.
    outer_scale_m : von Kármán outer scale L0.
    noise_rad2 : WFS noise variance per subaperture in rad² at ``noise_wavelength_m``.
    noise_wavelength_m : wavelength at which ``noise_rad2`` is given (the WFS wavelength).
    wavelength_m : science wavelength λ, at which errors are reported.
    zenith_deg : zenith angle γ of the line of sight.
    noise_loop_delay_frames : ``None`` (the default): the propagated noise is reported open loop,
        as the reconstructor propagates one measurement's noise. A number d ≥ 0 of frames: the
        closed-loop convention of TipTop/P3 for ``[RTC] LoopDelaySteps_HO = d``, the noise
        variance times :func:`p3_noise_gain` (0.444 for d = 2). The tomographic part and the
        reconstructor do not change.
    """

    telescope_diameter_m: float = 39.3
    subaperture_m: float = 0.5
    dm_pitch_m: float = 0.5
    n_lgs: int = 6
    asterism_diameter_arcmin: float = 2.0
    lgs_altitude_m: float | None = 90_000.0
    outer_scale_m: float = 25.0
    noise_rad2: float = 1.0
    noise_wavelength_m: float = 589e-9
    wavelength_m: float = 500e-9
    zenith_deg: float = 0.0
    noise_loop_delay_frames: float | None = None

    def __post_init__(self) -> None:
        for name in (
            "telescope_diameter_m",
            "subaperture_m",
            "dm_pitch_m",
            "outer_scale_m",
            "noise_wavelength_m",
            "wavelength_m",
        ):
            v = getattr(self, name)
            _check_number(name, v)
            if not v > 0:
                raise SystemConfigError(name, f"must be > 0, got {v}")
        if isinstance(self.n_lgs, bool) or not isinstance(self.n_lgs, (int, np.integer)):
            raise SystemConfigError("n_lgs", f"must be an integer, got {self.n_lgs!r}")
        if not 1 <= self.n_lgs <= MAX_GUIDE_STARS:
            raise SystemConfigError("n_lgs", f"must be between 1 and {MAX_GUIDE_STARS}")
        _check_number("asterism_diameter_arcmin", self.asterism_diameter_arcmin)
        if not 0 <= self.asterism_diameter_arcmin <= MAX_ASTERISM_ARCMIN:
            raise SystemConfigError(
                "asterism_diameter_arcmin",
                f"must be within [0, {MAX_ASTERISM_ARCMIN}] arcmin (the Fourier model's valid "
                f"range on an ELT), got {self.asterism_diameter_arcmin}",
            )
        if self.lgs_altitude_m is not None:
            _check_number("lgs_altitude_m", self.lgs_altitude_m)
            if not self.lgs_altitude_m > 0:
                raise SystemConfigError("lgs_altitude_m", "must be > 0 m, or null for NGS")
        _check_number("noise_rad2", self.noise_rad2)
        if not self.noise_rad2 >= 0:
            raise SystemConfigError("noise_rad2", f"must be >= 0, got {self.noise_rad2}")
        _check_number("zenith_deg", self.zenith_deg)
        if not 0 <= self.zenith_deg <= 70:
            raise SystemConfigError(
                "zenith_deg", f"must be within [0, 70] deg, got {self.zenith_deg}"
            )
        if self.noise_loop_delay_frames is not None:
            _check_number("noise_loop_delay_frames", self.noise_loop_delay_frames)
            if not 0 <= self.noise_loop_delay_frames <= MAX_LOOP_DELAY_FRAMES:
                raise SystemConfigError(
                    "noise_loop_delay_frames",
                    f"must be within [0, {MAX_LOOP_DELAY_FRAMES:g}] frames, or null for open "
                    f"loop, got {self.noise_loop_delay_frames}",
                )
        if self.subaperture_m > self.telescope_diameter_m:
            raise SystemConfigError("subaperture_m", "is larger than the telescope")

    # -- derived quantities -------------------------------------------------------------------
    @property
    def airmass(self) -> float:
        return 1.0 / math.cos(math.radians(self.zenith_deg))

    @property
    def cutoff_frequency(self) -> float:
        """DM cut-off 1/(2 pitch) in m⁻¹: the half-width of the square controlled domain."""
        return 0.5 / self.dm_pitch_m

    @property
    def noise_rad2_at_science(self) -> float:
        """Noise variance per subaperture scaled to the science wavelength: σ² (λ_wfs/λ)²."""
        return self.noise_rad2 * (self.noise_wavelength_m / self.wavelength_m) ** 2

    @property
    def noise_variance_gain(self) -> float:
        """Factor on the propagated noise variance: 1 open loop, P3's closed-loop gain else."""
        return p3_noise_gain(self.noise_loop_delay_frames)

    @property
    def lgs_range_m(self) -> float | None:
        """Distance to the LGS along the line of sight (H sec γ), None for NGS."""
        return None if self.lgs_altitude_m is None else self.lgs_altitude_m * self.airmass

    def guide_star_directions(
        self, asterism_diameter_arcmin: float | None = None
    ) -> NDArray[np.float64]:
        """Guide-star directions α_k (rad), shape (n_lgs, 2), evenly on a circle of radius Θ/2."""
        theta = (
            self.asterism_diameter_arcmin
            if asterism_diameter_arcmin is None
            else asterism_diameter_arcmin
        )
        radius = 0.5 * theta * ARCMIN
        phi = 2.0 * np.pi * np.arange(self.n_lgs) / self.n_lgs
        return radius * np.stack([np.cos(phi), np.sin(phi)], axis=-1)

    def replace(self, **changes: Any) -> SystemConfig:
        return dataclasses.replace(self, **changes)

    # -- (de)serialisation ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> SystemConfig:
        """Build from a mapping of overrides; unknown keys and wrong types name the field."""
        if data is None:
            return cls()
        if not isinstance(data, dict):
            raise SystemConfigError("system", "must be a JSON object")
        known = {f.name for f in dataclasses.fields(cls)}
        for key in data:
            if key not in known:
                raise SystemConfigError(
                    key, f"unknown system parameter; known: {', '.join(sorted(known))}"
                )
        values = dict(data)
        if (
            "n_lgs" in values
            and isinstance(values["n_lgs"], float)
            and values["n_lgs"].is_integer()
        ):
            values["n_lgs"] = int(values["n_lgs"])
        for key, v in values.items():
            if key in ("lgs_altitude_m", "noise_loop_delay_frames") and v is None:
                continue
            if key == "n_lgs":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise SystemConfigError(key, f"must be a number, got {v!r}")
            values[key] = float(v)
        return cls(**values)


def _check_number(name: str, v: object) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise SystemConfigError(name, f"must be a number, got {v!r}")
    if not math.isfinite(float(v)):
        raise SystemConfigError(name, f"must be finite, got {v}")
