"""YADE's own wet law on the bench's aggregate: ViscElCapMat with the Willett capillary law.

Run by wetlib/drivers/peers.py as `/usr/bin/python3 peers/yade_native_wet.py PACKING.npz STEPS WARMUP`
(module mode: no launcher, so no console or XMLRPC port is opened). Contact values are Table 1's
pair values (ViscElMat combines two materials in series: each gets twice the pair value). YADE's
capillary laws have no exponential law and no force in contact (see FACTS), so this row does
the same work per pair as ours (a bridge on every contact, held to rupture), not the same law.
Prints one JSON line: timed seconds, interactions (real) before and after the timed steps,
the bridges after them (liqBridgeCreated) and of those the ones stretched beyond contact
(liqBridgeActive: where YADE's capillary force acts).
"""
import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import numpy as np  # noqa: E402

from wetlib.physics.params import Params  # noqa: E402
from wetlib.engines.yade_env import import_yade  # noqa: E402

yade = import_yade()
from yade import Vector3, utils  # noqa: E402
from yade import wrapper as yw  # noqa: E402

O = yade.Omega()


def main(path, steps, warmup):
    z = np.load(path)
    pos, radii, V_b = z["pos"], z["radii"], float(z["V_b"])
    m = Params().material          # Table 1; each material gets twice the pair value
    mat = yw.ViscElCapMat(kn=2 * m.kn, ks=2 * m.kt, cn=2 * m.gamma_n, cs=2 * m.gamma_t,
                          frictionAngle=math.atan(m.mu), density=m.rho, Capillar=True, Vb=V_b,
                          gamma=0.072, theta=0.0, CapillarType="Willett_analytic")
    O.materials.append(mat)
    O.bodies.append([utils.sphere(tuple(p), float(r), material=mat) for p, r in zip(pos, radii)])
    f = 1.2    # pairs within 0.2 R of contact stay in the collider: bridges reach ~0.1 R
    O.engines = [yw.ForceResetter(),
                 yw.InsertionSortCollider([yw.Bo1_Sphere_Aabb(aabbEnlargeFactor=f)],
                                          verletDist=0.1 * 2 * float(radii.mean())),
                 yw.InteractionLoop([yw.Ig2_Sphere_Sphere_ScGeom(interactionDetectionFactor=f)],
                                    [yw.Ip2_ViscElCapMat_ViscElCapMat_ViscElCapPhys()],
                                    [yw.Law2_ScGeom_ViscElCapPhys_Basic()]),
                 yw.NewtonIntegrator(damping=0.0)]
    O.dt = 8e-8
    for _ in range(warmup):
        O.step()
    before = sum(1 for i in O.interactions if i.isReal)
    t0 = time.perf_counter()
    for _ in range(steps):
        O.step()
    wall = time.perf_counter() - t0
    after = sum(1 for i in O.interactions if i.isReal)
    bridges = sum(1 for i in O.interactions if i.isReal and i.phys.liqBridgeCreated)
    stretched = sum(1 for i in O.interactions if i.isReal and i.phys.liqBridgeActive)
    print(json.dumps({"wall_s": wall, "pairs_before": before, "pairs_after": after,
                      "bridges_after": bridges, "stretched_after": stretched}))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
