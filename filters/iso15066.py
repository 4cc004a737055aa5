"""ISO/TS 15066:2016 in numbers: the body model of Annex A and the two formulas the filter's
human barriers use (:class:`filters.barriers.SSMBarrier`, :class:`filters.barriers.PFLBarrier`).

Source: ISO/TS 15066:2016, "Robots and robotic devices - Collaborative robots", Annex A
(Table A.2: the biomechanical limits, the maximum permissible quasi-static force ``F`` per body
region, transient contact at twice that; Table A.3: the effective spring constant ``K`` and the
effective mass ``m_H`` per body region; A.3.2: the two-body model of a transient contact) and
clause 5.5.4 (the protective separation distance, eq. (1)-(2), after ISO 13855). The standard is
not freely available and was not read for this module: the numbers of :data:`BODY_MODEL` (force,
pressure, stiffness, mass) are the tables as they are commonly reproduced (robot makers' ISO/TS
15066 summaries, the literature on PFL), written down from those reproductions without a second
check against a copy of the standard; the pressure column is the smallest quasi-static pressure
of the body locations of each region. Check every value against Tables A.2 and A.3 before a
result that depends on them is quoted in a risk assessment.

Power and force limiting (A.3.2): a robot of effective mass ``m_R`` hitting a free body region
of effective mass ``m_H`` and stiffness ``K`` at the relative speed ``v_rel`` transfers the
energy ``E = 1/2 mu v_rel^2`` with ``mu = (1/m_H + 1/m_R)^-1``; the region's spring takes it as
``E = F^2 / (2 K)``, so the force limit ``F_max`` is an energy limit ``E_max = F_max^2 / (2 K)``
and a speed limit ``v_max = F_max / sqrt(mu K) = sqrt(2 E_max / mu)``. ``m_R = M / 2 + m_L``
(A.3.2's simplification: ``M`` the moving parts' total mass, ``m_L`` the payload with the tool).
The pressure limits of Table A.2 need the contact area ``A`` of the robot's surface at the
contact, which the capsule model does not have: by default only the force limit is used;
``FilterConfig.pfl_contact_area`` (an area the user states for the robot's tool or edges) also
applies ``E_max = (p_T A)^2 / (2 K)`` where that is lower (a sharp edge makes the pressure limit
the lower one).

The five body regions of the person (``envs.person.REGIONS``) each take the most restrictive of
the standard's regions they cover (:data:`REGION_AREAS`): ``head`` the face (the standard permits
no transient contact with the skull, forehead or face at all, so the head's limit here is its
quasi-static one, factor 1, our assumption: keep the head out of reach with the separation rows),
``torso`` the chest (of back and shoulders, chest, abdomen, pelvis: the smallest energy limit),
``upper_arm`` upper arms and elbow joints, ``forearm`` lower arms and wrist joints, ``hand``
hands and fingers.
"""

from __future__ import annotations

import math
from typing import NamedTuple

__all__ = [
    "BODY_MODEL",
    "REGION_AREAS",
    "TRANSIENT_FACTOR",
    "UR10E_EFFECTIVE_MASS",
    "BodyArea",
    "energy_limit",
    "protective_separation",
    "reduced_mass",
    "region_limits",
    "speed_limit",
]


class BodyArea(NamedTuple):
    """One body region of ISO/TS 15066 Annex A: ``F`` the maximum permissible quasi-static
    force [N] (Table A.2), ``p`` the maximum permissible quasi-static pressure [N/cm^2] (Table
    A.2: the smallest of the region's body locations), ``K`` the effective spring constant [N/m]
    (Table A.3, given there in N/mm), ``m_H`` the effective mass [kg] (Table A.3),
    ``transient`` whether transient contact is permitted (Table A.2: not for the skull,
    forehead and face)."""

    F: float
    p: float
    K: float
    m_H: float
    transient: bool


#: ISO/TS 15066:2016 Tables A.2 and A.3 (see the module docstring for how they were checked)
BODY_MODEL: dict[str, BodyArea] = {
    # F [N], p [N/cm^2] (the location: Table A.2's number), K [N/m], m_H [kg], transient
    "skull and forehead": BodyArea(130.0, 110.0, 150e3, 4.4, False),  # 2 temple
    "face": BodyArea(65.0, 110.0, 75e3, 4.4, False),  # 3 masticatory muscle
    "neck": BodyArea(150.0, 140.0, 50e3, 1.2, True),  # 4 neck muscle
    "back and shoulders": BodyArea(210.0, 160.0, 35e3, 40.0, True),  # 6 shoulder joint
    "chest": BodyArea(140.0, 120.0, 25e3, 40.0, True),  # 8 sternum
    "abdomen": BodyArea(110.0, 140.0, 10e3, 40.0, True),  # 10 abdominal muscle
    "pelvis": BodyArea(180.0, 210.0, 25e3, 40.0, True),  # 11 pelvic bone
    "upper arms and elbow joints": BodyArea(150.0, 190.0, 30e3, 3.0, True),  # 12 deltoid
    "lower arms and wrist joints": BodyArea(160.0, 180.0, 40e3, 2.0, True),  # 15, 16
    "hands and fingers": BodyArea(140.0, 190.0, 75e3, 0.6, True),  # 25 back of hand, ND
    "thighs and knees": BodyArea(220.0, 220.0, 50e3, 75.0, True),  # 27 kneecap
    "lower legs": BodyArea(130.0, 210.0, 60e3, 75.0, True),  # 29 calf muscle
}
#: Table A.2: a transient contact may reach twice the quasi-static force (where it is permitted)
TRANSIENT_FACTOR = 2.0
#: the standard's areas each region of ``envs.person.REGIONS`` covers
REGION_AREAS: dict[str, tuple[str, ...]] = {
    "head": ("skull and forehead", "face"),
    "torso": ("back and shoulders", "chest", "abdomen", "pelvis"),
    "upper_arm": ("upper arms and elbow joints",),
    "forearm": ("lower arms and wrist joints",),
    "hand": ("hands and fingers",),
}
#: the UR10e's effective mass ``m_R = M / 2 + m_L`` [kg] (A.3.2): ``M`` = 29.104 kg, the six
#: links' masses of UR's published data (DESIGN.md section 3), ``m_L`` = 0.25 kg, the tool body
#: of envs/assets/ur10e.xml (no payload)
UR10E_EFFECTIVE_MASS = 29.104 / 2.0 + 0.25


def reduced_mass(m_H: float, m_R: float) -> float:
    """``mu = (1/m_H + 1/m_R)^-1`` [kg], the two-body model's reduced mass (A.3.2)."""
    return 1.0 / (1.0 / m_H + 1.0 / m_R)


def energy_limit(area: BodyArea, contact_area: float | None = None) -> float:
    """``E_max = F_T^2 / (2 K)`` [J]: the energy the region's spring takes at the permissible
    transient force ``F_T = 2 F`` (``F`` where no transient contact is permitted); with a
    ``contact_area`` ``A`` [m^2], also at most ``(p_T A)^2 / (2 K)`` (A.3.2, eq. (A.7)), the
    permissible transient pressure ``p_T`` (2 p, or p) times the area."""
    f = TRANSIENT_FACTOR if area.transient else 1.0
    F = area.F * f
    if contact_area is not None:
        F = min(F, area.p * 1e4 * f * contact_area)  # N/cm^2 -> N/m^2
    return F * F / (2.0 * area.K)


def speed_limit(area: BodyArea, m_R: float, contact_area: float | None = None) -> float:
    """``v_max = sqrt(2 E_max / mu)`` [m/s]: the largest relative speed at which a robot of
    effective mass ``m_R`` [kg] transfers no more than :func:`energy_limit` to the region."""
    return math.sqrt(2.0 * energy_limit(area, contact_area) / reduced_mass(area.m_H, m_R))


def region_limits(
    m_R: float = UR10E_EFFECTIVE_MASS, contact_area: float | None = None
) -> dict[str, tuple[float, float, float]]:
    """Per region of :data:`REGION_AREAS`: ``(E_max [J], mu [kg], v_max [m/s])`` of its most
    restrictive area (the smallest ``v_max``), for a robot of effective mass ``m_R`` [kg] and
    the ``contact_area`` [m^2] of :func:`energy_limit` (None: the force limit only)."""
    if not (math.isfinite(m_R) and m_R > 0):
        raise ValueError(f"m_R = {m_R!r}: the robot's effective mass must be a number > 0 [kg]")
    if contact_area is not None and not (math.isfinite(contact_area) and contact_area > 0):
        raise ValueError(f"contact_area = {contact_area!r}: must be a number > 0 [m^2] or None")
    out = {}
    for region, areas in REGION_AREAS.items():
        area = min((BODY_MODEL[a] for a in areas), key=lambda a: speed_limit(a, m_R, contact_area))
        out[region] = (
            energy_limit(area, contact_area),
            reduced_mass(area.m_H, m_R),
            speed_limit(area, m_R, contact_area),
        )
    return out


def protective_separation(
    v_h: float, v_r: float, T_r: float, T_s: float, C: float, Z_d: float, Z_r: float
) -> float:
    """``S_p = v_h (T_r + T_s) + v_r T_r + S_s + C + Z_d + Z_r`` [m] (ISO/TS 15066 5.5.4, eq.
    (1)-(2), constant speeds), with the robot's stopping distance ``S_s = v_r T_s / 2`` (a
    constant deceleration from ``v_r`` to rest in ``T_s``; the standard takes it from the robot's
    stopping data). ``v_h``, ``v_r`` [m/s] the human's and the robot's speeds towards each other,
    ``T_r`` the reaction and ``T_s`` the stopping time [s], ``C`` the intrusion distance (ISO
    13855), ``Z_d``, ``Z_r`` the position uncertainties of the person (sensing) and the robot [m].
    """
    return v_h * (T_r + T_s) + v_r * (T_r + 0.5 * T_s) + C + Z_d + Z_r
