"""Measures of SPEC section 6: stress tensor and its parts, energies, bridges, fragments."""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from scipy.spatial import ConvexHull

from ..physics.portable_math import dot   # not `@`: the same bits on every CPU (stop rules read these)

def hull_volume(pos, radii, n_dirs=26):
    """Volume of the convex hull of the spheres (each sampled by 26 surface points)."""
    dirs = np.array([(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)
                     if (a, b, c) != (0, 0, 0)], dtype=float)
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    pts = (pos[:, None, :] + radii[:, None, None] * dirs[None]).reshape(-1, 3)
    return ConvexHull(pts).volume


PARTS = ("contact", "capillary", "viscous")


def running_mean(y, n_rows=None, causal=False):
    """Running mean over 1/25 of the series (fewer points at the ends), since single samples
    carry the grain-scale spikes of the inertial regime. Centred (the summaries' peak and
    plateau, as every committed row was measured), or causal: the mean of the window ending
    at each sample, so that no value precedes its cause (every figure draws this one; its
    peak is the centred one's, half a window later)."""
    y = np.asarray(y, dtype=float)
    w = max(1, len(y) // 25) if n_rows is None else n_rows
    if causal:
        ok = np.isfinite(y)
        c = np.concatenate([[0.0], np.cumsum(np.where(ok, y, 0.0))])
        m = np.concatenate([[0], np.cumsum(ok)])
        hi = np.arange(1, len(y) + 1)
        lo = np.maximum(0, hi - w)
        cnt = m[hi] - m[lo]
        return np.where(cnt > 0, (c[hi] - c[lo]) / np.maximum(cnt, 1), np.nan)
    ok = np.isfinite(y)            # missing samples (e.g. no forces yet at t = 0) are skipped
    c = np.concatenate([[0.0], np.cumsum(np.where(ok, y, 0.0))])
    m = np.concatenate([[0], np.cumsum(ok)])
    k = np.arange(len(y))
    lo = np.maximum(0, k - w // 2)
    hi = np.minimum(len(y), k - w // 2 + w)
    cnt = m[hi] - m[lo]
    return np.where(cnt > 0, (c[hi] - c[lo]) / np.maximum(cnt, 1), np.nan)


# The impact stress, measured so that no value precedes its cause (issue 41): one bandwidth in
# ms for every speed. The touchdown spike (the first grains' collision with the plane, a few
# samples of tens of kPa) is reported apart from the hump of the aggregate's deceleration that
# follows, which is the peak of a trailing mean over IMPACT_WINDOW_S with the spike's samples
# left out. The hump at half and twice the window says how much the number owes the filter.
IMPACT_WINDOW_S = 2e-4
IMPACT_SPIKE_S = 5e-5


def _touchdown(t, n_wall_contacts, spike_s):
    """(index of the first output row touching the plane, or None; the spike's rows)."""
    touched = np.nonzero(np.asarray(n_wall_contacts) > 0)[0]
    if not len(touched) or len(t) < 2:
        return None, None
    t0 = t[touched[0]]
    return touched[0], (t >= t0) & (t <= t0 + spike_s)


def impact_series(columns, sampling=None):
    """(sigma_zz, touching, sampling) of an impact's rows, from a mapping of column names to
    series (a time series table): the means over each row's interval where the rows carry them
    (touching from the first step with a ground force), else the snapshots of each row's last
    step (touching from the first row with a ground contact). sampling: ask for one."""
    if sampling is None:
        sampling = "interval_mean" if "sigma_zz_interval" in columns else "snapshot"
    if sampling == "interval_mean":
        return (np.asarray(columns["sigma_zz_interval"], float),
                np.abs(np.nan_to_num(np.asarray(columns["F_ground_z_interval"], float))) > 0,
                sampling)
    return (np.asarray(columns["sigma_zz"], float), np.asarray(columns["n_wall_contacts"]) > 0,
            sampling)


def impact_curve(t, sigma, n_wall_contacts, window_s=IMPACT_WINDOW_S, spike_s=IMPACT_SPIKE_S):
    """The impact stress as the figures draw it: a trailing mean over window_s of sigma_zz
    without the touchdown spike's samples (whose peak impact_stress reports apart)."""
    t, sigma = np.asarray(t, float), np.asarray(sigma, float)
    k0, spike = _touchdown(t, n_wall_contacts, spike_s)
    held = sigma if spike is None else np.where(spike, np.nan, sigma)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else window_s
    return running_mean(held, max(1, int(round(window_s / dt))), causal=True)


def impact_stress(t, sigma, n_wall_contacts, window_s=IMPACT_WINDOW_S, spike_s=IMPACT_SPIKE_S):
    """Touchdown time, spike and hump of an impact's sigma_zz series (SI units); {} before any
    touchdown."""
    t = np.asarray(t, float)
    sigma = np.asarray(sigma, float)
    k0, spike = _touchdown(t, n_wall_contacts, spike_s)
    if k0 is None:
        return {}
    t0 = t[k0]
    out = {"touchdown_time": float(t0),
           "touchdown_spike_sigma_zz": float(np.nanmax(np.where(spike, sigma, np.nan)))}
    for tag, w in (("", window_s), ("_half_window", window_s / 2), ("_twice_window", 2 * window_s)):
        mean = impact_curve(t, sigma, n_wall_contacts, w, spike_s)
        after = (t > t0 + spike_s) & np.isfinite(mean)
        if not after.any():
            continue
        k = int(np.nanargmax(np.where(after, mean, -np.inf)))
        out[f"hump_sigma_zz{tag}"] = float(mean[k])
        if not tag:
            out["hump_time"] = float(t[k])
    out["hump_window_ms"] = window_s * 1e3
    return out


def stress_tensor(inter, volume):
    """sigma = (1/V) sum_c f^c (x) l^c per part and in total (compression positive).

    f: force on j, l: branch vector from i to j (to the contact point for a wall).
    """
    out = {}
    total = np.zeros((3, 3))
    for part in PARTS:
        f = inter.get("f_" + part)
        s = np.zeros((3, 3)) if f is None else np.einsum("ki,kj->ij", f, inter["branch"]) / volume
        out[part] = s
        total = total + s
    out["total"] = total
    return out


def aggregate_volume(pos, radii, fixed):
    mob = ~fixed
    return hull_volume(pos[mob], radii[mob])


def kinetic_potential(pos, vel, radii, fixed, rho, g_norm, z_ref):
    mob = ~fixed
    m = rho * 4.0 / 3.0 * np.pi * radii[mob] ** 3
    v = vel[mob]
    return {"E_cx": 0.5 * dot(m, v[:, 0] ** 2), "E_cz": 0.5 * dot(m, v[:, 2] ** 2),
            "E_k": 0.5 * dot(m, np.einsum("ij,ij->i", v, v)),
            "E_p": dot(m, pos[mob, 2] - z_ref) * g_norm}


def counts(inter, n_particles, n_bridges):
    """Contacts (particle-particle and with walls) and live bridges."""
    if inter is None:
        return {"n_contacts": 0, "n_wall_contacts": 0, "n_bridges": n_bridges}
    pp = inter["j"] < n_particles
    c = inter["contact"] & (np.linalg.norm(inter["f_contact"], axis=1) > 0)
    out = {"n_contacts": int(np.sum(c & pp)), "n_wall_contacts": int(np.sum(c & ~pp))}
    out["n_bridges"] = n_bridges
    return out


# Two grains touch when their surfaces are closer than this share of their mean diameter. A
# free-falling dry aggregate carries no contact force, so touching cannot mean overlapping:
# its relaxed neighbours sit 1e-7 d apart (287 pairs below 1e-4 d, 295 below 1e-3 d in the
# 100-grain QUICK aggregate), while grains the impact separates open gaps of 1e-2 d within a
# millisecond. Both sides of the threshold are orders of magnitude away.
TOUCH_GAP = 1e-3


def fragments(pos, radii, fixed, bridge_pairs):
    """Fragments as the agglomerate-impact literature counts them: clusters of mobile grains
    held together by contacts (touching, TOUCH_GAP) or liquid bridges; a wall joins nothing.
    n_clusters: the clusters of at least two grains; n_singles: the grains alone;
    largest_fragment: the largest cluster's share of the mobile mass (its grains:
    largest_fragment_grains). A dry aggregate whose grains touch is one cluster, as a wet one
    is. Positions are not wrapped: no periodic scene counts fragments."""
    from scipy.spatial import cKDTree
    n = len(radii)
    mob = np.nonzero(~fixed)[0]
    reach = 2.0 * float(radii[mob].max()) * (1.0 + TOUCH_GAP)
    near = cKDTree(pos[mob]).query_pairs(reach, output_type="ndarray")
    i, j = mob[near[:, 0]], mob[near[:, 1]]
    gap = np.linalg.norm(pos[i] - pos[j], axis=1) - radii[i] - radii[j]
    touch = gap <= TOUCH_GAP * (radii[i] + radii[j])
    i, j = i[touch], j[touch]
    if bridge_pairs is not None:
        bi, bj = bridge_pairs
        keep = bj < n
        i, j = np.concatenate([i, bi[keep]]), np.concatenate([j, bj[keep]])
    g = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    mass = radii ** 3
    grains = np.bincount(lab[mob], minlength=lab.max() + 1)
    share = np.bincount(lab[mob], weights=mass[mob], minlength=lab.max() + 1) / mass[mob].sum()
    return {"n_clusters": int(np.count_nonzero(grains >= 2)),
            "n_singles": int(np.count_nonzero(grains == 1)),
            "largest_fragment": float(share.max()), "largest_fragment_grains": int(grains.max())}


FRONT_PERCENTILES = (95, 99, 100)


def column_shape(pos, radii, fixed, L0):
    """Runout (front position minus L0, over L0) and final height, from the mobile grains
    (the fronts from those on the bed).

    The front is the 99th percentile of x + R, so that one grain bouncing ahead
    does not set the runout; runout_95 and runout_100 (the foremost grain) show how much
    that choice matters. n_off_bed counts the grains whose centre is below the bed's
    top (z = 0; a grain resting on the bed has its centre above it): they rolled off the
    bed's end and fall freely, and their kinetic energy is not the deposit's.
    """
    mob = ~fixed
    on_bed = mob & (pos[:, 2] >= 0.0)
    x = pos[on_bed, 0] + radii[on_bed]
    fronts = np.percentile(x, FRONT_PERCENTILES) if len(x) else np.full(len(FRONT_PERCENTILES), np.nan)
    out = {f"runout_{q}": float((f - L0) / L0) for q, f in zip(FRONT_PERCENTILES, fronts)}
    out.update({"front": float(fronts[FRONT_PERCENTILES.index(99)]), "runout": out["runout_99"],
                "height": float(np.max(pos[mob, 2] + radii[mob])),
                "n_off_bed": int(np.count_nonzero(pos[mob, 2] < 0.0))})
    return out


def deposit_kinetic(pos, vel, radii, fixed, rho):
    """Kinetic energy of the grains on the bed (centre above its top, z = 0)."""
    on_bed = ~fixed & (pos[:, 2] >= 0.0)
    m = rho * 4.0 / 3.0 * np.pi * radii[on_bed] ** 3
    v = vel[on_bed]
    return 0.5 * dot(m, np.einsum("ij,ij->i", v, v))
