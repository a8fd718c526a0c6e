"""The named state records between the engines and the compiled kernels (fast_kernels.py).

A kernel takes the state it reads and writes as five records, not forty arrays by position:
the bodies, the walls, the pairs (the neighbour list and the step's pair arrays), the contacts
(the columns each law part declares in its CONTACT_STATE, by the part's own names) and the
bridges. numba types a namedtuple of arrays by its fields: a misspelt field fails at compile
time, and reading one costs nothing at run time (the kernels' instruction counts are the same,
results/bench/instructions.csv).

A column of a part not in the step is an empty array in its record, so the records' types,
and with them the compiled kernels, are the same for every run (no second compilation).

One rule, from a numba 0.56 defect (Debian's; `tests/test_fast_engine.py` holds it): a write
made inside a `prange` body through a record's field (`P.fj[k, 0] = f`, also in a function
inlined there) is silently dropped; a write through a local name bound outside the loop
(`fj = P.fj`) is kept. So `run_steps` unpacks the records into local names before its
parallel loops, and the pair functions it calls there (`_pair`, `_energy_terms`, `_bridge`)
take arrays; the serial kernels (`_near_pairs`, `_interval_sum`, `_migrate`,
`liquid_forces`) take the records.
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np

from ..physics import law

Bodies = namedtuple("Bodies", "pos vel angvel radii inv_m inv_I g_mobile ext ref_pos")
Walls = namedtuple("Walls", "points normals velocities ref_points force")
# flag: 0 no force, 1 a bridge only, 2 a contact (last step); rec: the recorded step's
# geometry and forces (0 rows on steps not recorded); esc, eterm: the energy budget's scratch
Pairs = namedtuple("Pairs", "i j ip jp jorder wall_pairs flag fj ti tj rec esc eterm")
# every part's per-contact columns, in law.PARTS order (tangential: u, n_prev; rolling: m_r)
CONTACT_COLUMNS = tuple(law.contact_state(tuple(p.NAME for p in law.PARTS)))
Contacts = namedtuple("Contacts", CONTACT_COLUMNS)
# the bridge table's columns (bridges.py), the events counted, and each grain's film
Bridges = namedtuple("Bridges", "alive V_b R lam d_rupt formed ruptured film")


def contacts(table):
    """The Contacts record of an engine's contact table: a column its parts did not declare
    is an empty (0, shape) array of the declared dtype, which no kernel reads."""
    cols = law.contact_state(tuple(p.NAME for p in law.PARTS))
    out = {}
    for name, (fill, shape) in cols.items():
        out[name] = (table[name] if name in table.data else
                     np.zeros((0,) + tuple(shape), dtype=np.asarray(fill).dtype))
    return Contacts(**out)


def bridges(liquid, formed, ruptured):
    """The Bridges record of a run's liquid bridges (bridges.LiquidBridges; None when dry:
    no pair has a bridge), its table's columns updated in place by the kernels, with the
    events counted per pair (formed, ruptured) and the films (empty: no migration)."""
    if liquid is None:
        z = np.zeros(len(formed))
        return Bridges(z.astype(np.bool_), z, z, z, z, formed, ruptured, np.zeros(0))
    t = liquid.table
    film = np.zeros(0) if liquid.film is None else liquid.film
    return Bridges(t["alive"], t["V_b"], t["R"], t["lam"], t["d_rupt"], formed, ruptured, film)


# the YADE liquid engine's hand-over arrays (fast_kernels.liquid_forces): each pair's force on
# j and its two bridge forces, the sums per body, and the packed list of bodies given to YADE
Handover = namedtuple("Handover", "fpair fc fv tot held body body_f stale")
