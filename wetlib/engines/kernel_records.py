"""The named state records between the engines and the compiled kernels (fast_kernels.py).

The engines hand the compiled step its state as five records, not forty arrays by position:
the bodies, the walls, the pairs (the neighbour list and the step's pair arrays), the contacts
(the columns each law part declares in its CONTACT_STATE, by the part's own names) and the
bridges; YADE's liquid engine hands its kernel the walls, the bridges and its hand-over arrays.
Fields are read by name: a misspelt field fails at the call, not as a wrong array in slot 31.

A column of a part not in the step is an empty array in its record, so the records' types,
and with them the compiled kernels, are the same for every run (no second compilation).

The compiled kernels take the arrays by position: `fast_kernels.run_steps` and
`liquid_forces` are Python functions that read the records' fields and call them. Three
measured reasons:
- numba 0.56 (Debian's) silently drops a write made inside a `prange` body through a record's
  field (`P.fj[k, 0] = f`, also in a function inlined there); a write through a local name
  bound before the loop is kept (`tests/test_fast_engine.py` holds both);
- a parallel step that unpacked the records into local names itself counted 24 more
  instructions a force-carrying pair than the same step given the arrays by position (wet
  aggregate with the budget 909 against 885, `make bench-instr`:
  results/bench/instructions_records_unpacked.csv against instructions_6dfde3a.csv);
- numba's dispatch of a call with namedtuples of arrays costs about 0.35 ms (their type is
  found field by field in Python), 28 times that of the same arrays by position: a compiled
  wrapper paid it on every call, and the packing builds call the step once a step (one call
  in `make bench-instr`'s 200 steps shows as 1492 instructions a dry force pair against 1482:
  `instructions_records_compiled_door.csv`). Reading the fields in Python costs about 10 us a
  call (a 100-grain `_advance(1)`, the best of 15: 62.6 us before the records, 72.0 with them).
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
_ALL_COLUMNS = law.contact_state(tuple(p.NAME for p in law.PARTS))
Contacts = namedtuple("Contacts", tuple(_ALL_COLUMNS))
# a column of a part not in the step: an empty array of its dtype, made once
_ABSENT = {name: np.zeros((0,) + tuple(shape), dtype=np.asarray(fill).dtype)
           for name, (fill, shape) in _ALL_COLUMNS.items()}
# the bridge table's columns (bridges.py), the events counted, and each grain's film
Bridges = namedtuple("Bridges", "alive V_b R lam d_rupt formed ruptured film")


def contacts(table):
    """The Contacts record of an engine's contact table: a column its parts did not declare
    is an empty (0, shape) array of the declared dtype, which no kernel reads."""
    return Contacts(**{name: table[name] if name in table.data else _ABSENT[name]
                       for name in _ALL_COLUMNS})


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
