"""The ISO/TS 15066 Annex A region table against the standard's values, typed by hand.

Independent reference: the "Result" table of ``ppcr_jax/data/SOURCES.md`` section 2
(Table A.2's quasi-static force F_qs, Table A.3's spring constant K and effective mass m_H,
for the 12 body regions of Table A.3) and its transient rule (F_T = 2·F_qs, none for
skull/forehead and face), typed here from that text, not read from ``iso_ts_15066.json``
(``tests/test_safety.py`` checks the loader against the JSON). A wrong number in the data
file, a unit slip in the loader (N/mm → N/m) or a region mapped to the wrong row fails here.
"""

from __future__ import annotations

import pytest

from ppcr_jax.core import iso15066

# Region key: (SOURCES.md's region name, F_qs [N], K [N/mm], m_H [kg]) as SOURCES.md states them.
ANNEX_A = {
    "skull": ("Skull/forehead", 130, 150, 4.4),
    "face": ("Face", 65, 75, 4.4),
    "neck": ("Neck", 150, 50, 1.2),
    "back": ("Back/shoulders", 210, 35, 40),
    "chest": ("Chest", 140, 25, 40),
    "abdomen": ("Abdomen", 110, 10, 40),
    "pelvis": ("Pelvis", 180, 25, 40),
    "upper_arm": ("Upper arm/elbow", 150, 30, 3),
    "lower_arm": ("Lower arm/wrist", 160, 40, 2),
    "hand": ("Hands/fingers", 140, 75, 0.6),
    "thigh": ("Thighs/knees", 220, 50, 75),
    "lower_leg": ("Lower legs", 130, 60, 75),
}
# Transient contact is "not permissible" on these regions (no F_T).
NO_TRANSIENT = {"skull", "face"}
# Table A.2 note c: F_T = 2·F_qs on every other region.
TRANSIENT_FACTOR = 2
# The table's numbers are small integers or one decimal; 1 N/mm = 1000 N/m exactly, so the
# only error allowed is float64 round-off of that product and of the factor 2.
TABLE_REL = 1e-12


def test_region_count():
    assert len(iso15066.regions()) == 12 == len(ANNEX_A)
    assert set(iso15066.regions()) == set(ANNEX_A)
    assert set(iso15066.REGIONS) == set(ANNEX_A)


@pytest.mark.parametrize("key", list(ANNEX_A))
def test_region_matches_annex_a(key):
    name, F_qs, K_N_per_mm, m_H = ANNEX_A[key]
    r = iso15066.region(key)
    assert r.key == key
    # the loader's Annex A spelling ("Upper arms and elbow joints") holds every word of
    # SOURCES.md's short name ("Upper arm/elbow"): the key maps to the right row
    for word in name.lower().replace("/", " ").split():
        assert word in r.name.lower(), (key, r.name)
    assert r.F_qs == pytest.approx(F_qs, rel=TABLE_REL)
    assert r.K == pytest.approx(1000.0 * K_N_per_mm, rel=TABLE_REL)  # N/mm → N/m
    assert r.m_H == pytest.approx(m_H, rel=TABLE_REL)
    if key in NO_TRANSIENT:
        assert r.F_T is None
    else:
        assert r.F_T == pytest.approx(TRANSIENT_FACTOR * F_qs, rel=TABLE_REL)
