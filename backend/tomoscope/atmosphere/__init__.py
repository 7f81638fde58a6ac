"""Turbulence profiles: integrated parameters, reference profiles, generation and file formats."""

from tomoscope.atmosphere.profile import (
    ARCMIN,
    ARCSEC,
    Profile,
    at_zenith_angle,
    cn2dh_from_fractions,
    cn2dh_total_from_r0,
    ground_fraction,
    mean_height_m,
    r0_from_cn2dh,
    r0_from_seeing,
    seeing_arcsec,
    tau0_s,
    theta0_arcsec,
    theta0_rad,
    validate_layers,
)

__all__ = [
    "ARCMIN",
    "ARCSEC",
    "Profile",
    "at_zenith_angle",
    "cn2dh_from_fractions",
    "cn2dh_total_from_r0",
    "ground_fraction",
    "mean_height_m",
    "r0_from_cn2dh",
    "r0_from_seeing",
    "seeing_arcsec",
    "tau0_s",
    "theta0_arcsec",
    "theta0_rad",
    "validate_layers",
]
