"""Integrated parameters against closed forms (Roddier 1981; Fried 1982; docs/design.md#units)."""

from __future__ import annotations

import numpy as np
import pytest

from tomoscope.atmosphere import profile as prof

K500 = 2.0 * np.pi / 500e-9
ARCSEC = np.pi / 648000.0


def test_r0_of_a_known_integral() -> None:
    # A constant Cn² = 1e-16 m^(-2/3) over a 3.3 km slab integrates to J = 3.3e-13 m^(1/3):
    # the Paranal median, whose r0 is 0.157 m at 500 nm (docs/generator.md).
    cn2, thickness = 1e-16, 3300.0
    heights = np.arange(0.0, thickness, 10.0)
    j = np.full(heights.size, cn2 * 10.0)
    expected = (0.423 * K500**2 * cn2 * thickness) ** (-3.0 / 5.0)
    assert prof.r0_from_cn2dh(j) == pytest.approx(expected, rel=1e-12)
    assert prof.r0_from_cn2dh(j) == pytest.approx(0.157, rel=0.01)


def test_r0_scales_as_j_to_minus_three_fifths_and_lambda_to_six_fifths() -> None:
    j = np.array([2e-13, 1e-13])
    r0 = prof.r0_from_cn2dh(j)
    assert prof.r0_from_cn2dh(4 * j) == pytest.approx(r0 * 4 ** (-0.6), rel=1e-12)
    assert prof.r0_from_cn2dh(j, wavelength_m=1e-6) == pytest.approx(r0 * 2 ** 1.2, rel=1e-12)


def test_r0_inverse_and_fractions() -> None:
    r0 = np.array([0.08, 0.157, 0.3])
    assert prof.r0_from_cn2dh(prof.cn2dh_total_from_r0(r0)[:, None]) == pytest.approx(r0)
    j = prof.cn2dh_from_fractions(np.array([[2.0, 1.0, 1.0]]), np.array([0.1]))
    assert j[0] / j[0].sum() == pytest.approx([0.5, 0.25, 0.25])
    assert prof.r0_from_cn2dh(j) == pytest.approx([0.1])


def test_theta0_equals_0314_r0_over_hbar() -> None:
    rng = np.random.default_rng(3)
    h = np.arange(100) * 250.0
    j = rng.lognormal(-32.0, 1.5, size=(50, 100))
    theta0 = prof.theta0_rad(j, h)
    # (2.91 / 0.423)^(-3/5) = 0.3143: the 0.314 of Fried (1982).
    coef = (2.91 / 0.423) ** (-3.0 / 5.0)
    assert theta0 == pytest.approx(coef * prof.r0_from_cn2dh(j) / prof.mean_height_m(j, h),
                                   rel=1e-12)
    assert coef == pytest.approx(0.314, abs=5e-4)


def test_theta0_of_a_single_layer() -> None:
    # One layer at h: θ0 = (2.91 k² J h^(5/3))^(-3/5) and h̄ = h exactly.
    h = np.array([0.0, 10000.0])
    j = np.array([0.0, 1e-13])
    assert prof.mean_height_m(j, h) == pytest.approx(10000.0)
    expected = (2.91 * K500**2 * 1e-13 * 10000.0 ** (5.0 / 3.0)) ** (-0.6) / ARCSEC
    assert prof.theta0_arcsec(j, h) == pytest.approx(expected, rel=1e-12)


def test_seeing_round_trip_and_paranal_value() -> None:
    r0 = np.array([0.05, 0.157, 0.4])
    assert prof.r0_from_seeing(prof.seeing_arcsec(r0)) == pytest.approx(r0, rel=1e-14)
    # 0.98 λ / r0 = 0.98 * 500e-9 / 0.157 rad = 0.644 arcsec: the Paranal median seeing.
    assert prof.seeing_arcsec(0.157) == pytest.approx(0.98 * 500e-9 / 0.157 / ARCSEC)
    assert prof.seeing_arcsec(0.157) == pytest.approx(0.64, abs=0.005)


@pytest.mark.parametrize("zenith_deg", [0.0, 30.0, 60.0])
def test_zenith_scaling(zenith_deg: float) -> None:
    h = np.array([0.0, 5000.0, 12000.0])
    j = np.array([2e-13, 5e-14, 3e-14])
    c = np.cos(np.deg2rad(zenith_deg))
    r0_z = prof.r0_from_cn2dh(j, zenith_deg=zenith_deg)
    th_z = prof.theta0_rad(j, h, zenith_deg=zenith_deg)
    assert r0_z == pytest.approx(prof.r0_from_cn2dh(j) * c ** 0.6, rel=1e-12)
    assert th_z == pytest.approx(prof.theta0_rad(j, h) * c ** 1.6, rel=1e-12)
    # The slant profile (h sec γ, J sec γ) seen at zenith gives the same numbers.
    hs, js = prof.at_zenith_angle(h, j, zenith_deg)
    assert prof.r0_from_cn2dh(js) == pytest.approx(r0_z, rel=1e-12)
    assert prof.theta0_rad(js, hs) == pytest.approx(th_z, rel=1e-12)


def test_zenith_out_of_range() -> None:
    with pytest.raises(ValueError, match="zenith_deg"):
        prof.r0_from_cn2dh([1e-13], zenith_deg=90.0)


def test_ground_fraction_and_tau0() -> None:
    h = np.array([0.0, 500.0, 1000.0, 5000.0])
    j = np.array([[3.0, 1.0, 1.0, 5.0], [1.0, 0.0, 0.0, 0.0]]) * 1e-14
    assert prof.ground_fraction(j, h) == pytest.approx([0.4, 1.0])
    assert prof.ground_fraction(j, h, below_m=1001.0) == pytest.approx([0.5, 1.0])
    # A uniform wind v: v̄ = v and τ0 = 0.314 r0 / v.
    v = np.full(h.size, 10.0)
    assert prof.mean_wind_m_s(j, v) == pytest.approx([10.0, 10.0])
    assert prof.tau0_s(j, v) == pytest.approx(0.314 * prof.r0_from_cn2dh(j) / 10.0)


@pytest.mark.parametrize(
    ("heights", "cn2dh", "field"),
    [
        ([0.0, 0.0], [1e-13, 1e-13], "heights_m"),
        ([0.0, -5.0], [1e-13, 1e-13], "heights_m"),
        ([0.0, np.nan], [1e-13, 1e-13], "heights_m"),
        ([0.0, 100.0], [1e-13, -1e-14], "cn2dh"),
        ([0.0, 100.0], [0.0, 0.0], "cn2dh"),
        ([0.0, 100.0], [1e-13], "cn2dh"),
    ],
)
def test_validate_layers_names_the_field(heights: list[float], cn2dh: list[float],
                                         field: str) -> None:
    with pytest.raises(ValueError, match=field):
        prof.Profile(np.asarray(heights), np.asarray(cn2dh))
