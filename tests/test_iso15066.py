"""ISO/TS 15066's numbers and formulas (filters.iso15066) against hand-computed examples, and
the FilterConfig options of the human rows, SSM and PFL refusing bad values."""

from __future__ import annotations

import math

import pytest

from filters import FilterConfig, FilterConfigError
from filters import iso15066 as iso


def test_reduced_mass_of_the_two_body_model():
    # mu = (1/m_H + 1/m_R)^-1: chest (40 kg) against the UR10e (29.104 / 2 + 0.25 = 14.802 kg)
    assert iso.UR10E_EFFECTIVE_MASS == pytest.approx(14.802)
    assert iso.reduced_mass(40.0, 14.802) == pytest.approx(40.0 * 14.802 / 54.802, rel=1e-12)
    assert iso.reduced_mass(0.6, 10.0) == pytest.approx(6.0 / 10.6, rel=1e-12)


def test_energy_limit_is_the_transient_force_squared_over_twice_the_stiffness():
    chest, hand, face = (iso.BODY_MODEL[k] for k in ("chest", "hands and fingers", "face"))
    # chest: F_T = 2 * 140 N, K = 25 N/mm: 280^2 / (2 * 25000) = 1.568 J
    assert iso.energy_limit(chest) == pytest.approx(1.568, rel=1e-12)
    # hand: 280^2 / (2 * 75000) = 0.52267 J
    assert iso.energy_limit(hand) == pytest.approx(78400.0 / 150000.0, rel=1e-12)
    # face: no transient contact, the quasi-static 65 N: 65^2 / (2 * 75000) = 0.028167 J
    assert iso.energy_limit(face) == pytest.approx(4225.0 / 150000.0, rel=1e-12)
    # with a contact area of 1 cm^2 the chest's pressure limit (2 * 120 N/cm^2 -> 240 N) is lower
    assert iso.energy_limit(chest, 1e-4) == pytest.approx(240.0**2 / 50000.0, rel=1e-12)
    # a large area leaves the force limit
    assert iso.energy_limit(chest, 1e-2) == iso.energy_limit(chest)


def test_speed_limit_of_a_region_from_its_energy_and_the_reduced_mass():
    hand = iso.BODY_MODEL["hands and fingers"]
    # m_R = 10 kg: mu = 6 / 10.6 kg, v_max = sqrt(2 * 0.52267 / 0.56604) = 1.35895 m/s
    assert iso.speed_limit(hand, 10.0) == pytest.approx(1.35895384599903, rel=1e-12)
    # E = 1/2 mu v_max^2 = E_max, whatever the masses
    for area in iso.BODY_MODEL.values():
        v = iso.speed_limit(area, 14.802)
        assert 0.5 * iso.reduced_mass(area.m_H, 14.802) * v * v == pytest.approx(
            iso.energy_limit(area), rel=1e-12
        )


def test_region_limits_take_the_most_restrictive_area_of_each_region():
    lim = iso.region_limits()
    assert set(lim) == {"head", "torso", "upper_arm", "forearm", "hand"}
    E, mu, v = lim["torso"]  # the chest: 1.568 J, mu 10.804 kg, 0.5388 m/s
    assert (E, mu) == (pytest.approx(1.568), pytest.approx(10.803985256012554))
    assert v == pytest.approx(math.sqrt(2 * 1.568 / 10.803985256012554), rel=1e-12)
    assert lim["head"][0] == pytest.approx(4225.0 / 150000.0)  # the face, quasi-static
    assert lim["hand"][2] == pytest.approx(1.3464186976801402, rel=1e-12)
    # the head allows the least speed, the hand the most
    speeds = {r: x[2] for r, x in lim.items()}
    assert min(speeds, key=speeds.get) == "head" and max(speeds, key=speeds.get) == "hand"
    # a heavier robot is allowed less speed everywhere
    heavy = iso.region_limits(50.0)
    assert all(heavy[r][2] < lim[r][2] for r in lim)


def test_body_model_table_has_every_region_of_annex_a_with_plausible_units():
    assert len(iso.BODY_MODEL) == 12
    for name, a in iso.BODY_MODEL.items():
        assert 60.0 <= a.F <= 250.0, name  # [N]
        assert 100.0 <= a.p <= 300.0, name  # [N/cm^2]
        assert 1e4 <= a.K <= 1.5e5, name  # [N/m] (Table A.3 gives N/mm)
        assert 0.5 <= a.m_H <= 75.0, name  # [kg]
    assert not iso.BODY_MODEL["face"].transient and iso.BODY_MODEL["chest"].transient
    assert all(a in iso.BODY_MODEL for areas in iso.REGION_AREAS.values() for a in areas)


def test_protective_separation_distance():
    # S_p = v_h (T_r + T_s) + v_r (T_r + T_s / 2) + C + Z_d + Z_r
    #     = 1.6 * 0.4 + 0.5 * 0.25 + 0 + 0.05 + 0.01 = 0.825 m
    assert iso.protective_separation(1.6, 0.5, 0.1, 0.3, 0.0, 0.05, 0.01) == pytest.approx(0.825)
    # ISO 13855's intrusion distance adds directly
    assert iso.protective_separation(0.0, 0.0, 0.1, 0.3, 0.85, 0.0, 0.0) == pytest.approx(0.85)


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("ssm_T_r", -0.1, ">= 0"),
        ("ssm_T_s", 0.0, "> 0"),
        ("ssm_T_s", math.nan, "> 0"),
        ("ssm_C", -0.01, ">= 0"),
        ("ssm_Z_d", -1.0, ">= 0"),
        ("ssm_Z_r", math.inf, ">= 0"),
        ("human_cutoff", 0.0, "> 0"),
        ("alpha_human", -1.0, "> 0"),
        ("human_margin", -0.1, ">= 0"),
        ("human_D_min", -0.25, ">= 0"),
        ("human_guided_capsules", -1, "integer >= 0"),
        ("human_guided_capsules", 1.5, "integer >= 0"),
        ("human_guided_capsules", True, "integer >= 0"),
        ("slack_weight_human", 0.0, "> 0"),
        ("pfl_robot_mass", 0.0, "> 0"),
        ("pfl_contact_area", -1e-4, "> 0"),
        ("pfl_speed_limits", {"knee": 0.5}, "unknown body region 'knee'"),
        ("pfl_speed_limits", {"hand": -1.0}, "must be a number > 0"),
        ("pfl_speed_limits", [("hand", 1.0)], "mapping"),
        ("ssm", "yes", "bool"),
        ("pfl", 1, "bool"),
    ],
)
def test_bad_human_config_values_raise_naming_the_value(field, value, words):
    with pytest.raises(ValueError, match=field) as info:
        FilterConfig(**{field: value})
    assert isinstance(info.value, FilterConfigError)
    assert words in str(info.value)


@pytest.mark.parametrize("option", ["ssm", "pfl"])
def test_ssm_and_pfl_need_the_human_rows(option):
    with pytest.raises(FilterConfigError, match="human_D_min"):
        FilterConfig(human_D_min=None, **{option: True})


def test_good_human_config_is_accepted_and_normalised():
    cfg = FilterConfig(ssm=True, pfl=True, pfl_speed_limits={"hand": 1, "head": 0.1})
    assert cfg.pfl_speed_limits == {"hand": 1.0, "head": 0.1}
    assert FilterConfig().ssm is False and FilterConfig().pfl is False


def test_region_limits_refuse_bad_masses_and_areas():
    with pytest.raises(ValueError, match="m_R"):
        iso.region_limits(0.0)
    with pytest.raises(ValueError, match="contact_area"):
        iso.region_limits(14.8, -1.0)
