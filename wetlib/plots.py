"""Figures from a run directory (matplotlib, Agg): one idea per figure, units on every axis."""
from __future__ import annotations

import os

import sys

import matplotlib


def headless():
    """Draw to files (Agg), except inside a notebook, whose own inline backend then stays."""
    if "ipykernel" not in sys.modules:
        matplotlib.use("Agg")


headless()
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from .measures import running_mean  # noqa: E402
from .rundir import load_run  # noqa: E402
from .rundir import run_label as _label  # noqa: E402


def _save(fig, path):
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=120, bbox_inches="tight")
    plt.close(fig)
    os.replace(tmp, path)


def plot_run(run_dir):
    run = load_run(run_dir)
    meta, ts, snaps = run.meta, run.timeseries, run.snapshots.npz
    scene = meta["scene"]
    # the figures follow what the run measured, not the scene's name: a stress history where
    # there is a stress (aggregates), a collapse where there is a runout (columns)
    if "sigma_zz" in ts:
        fig, ax = plt.subplots(figsize=(6, 4))
        t_ms = ts["time"] * 1e3
        # instantaneous samples carry grain-scale spikes: show them faintly, and a running
        # mean over 1/25 of the run that the eye can read
        w = max(1, len(ts) // 25)
        smooth = running_mean
        ax.plot(t_ms, ts["sigma_zz"], color="0.8", lw=0.6, label="total (each sample)")
        ax.plot(t_ms, smooth(ts["sigma_zz"]), "k-", label=f"total (running mean of {w})")
        for part, style in (("contact", "--"), ("capillary", ":"), ("viscous", "-.")):
            col = f"sigma_zz_{part}"
            if col in ts and np.any(ts[col] != 0):
                ax.plot(t_ms, smooth(ts[col]), style, label=f"{part} (running mean)")
        # the running means set the range (the raw samples' spikes may leave it), with room
        # above for the legend
        means = [smooth(ts[c]) for c in ts if c.startswith("sigma_zz")]
        lo = min(0.0, float(np.nanmin([m.min() for m in means])))
        hi = float(np.nanmax([m.max() for m in means]))
        ax.set_ylim(1.2 * lo, 1.45 * hi if hi > 0 else None)
        ax.set_xlabel("time (ms)")
        ax.set_ylabel("mean vertical stress sigma_zz (Pa)")
        ax.set_title(f"{scene}: {_label(meta)}", fontsize=9)
        ax.legend(fontsize=7, ncol=2, loc="upper right")
        _save(fig, os.path.join(run_dir, "stress.png"))
        force_chains(run_dir, meta, snaps)
    if "runout" in ts:
        fig, ax = plt.subplots(figsize=(6, 4))
        Ep0 = ts["E_p"].iloc[0]
        ax.plot(ts["time"], ts["E_cx"] / Ep0, label="E_cx / E_p0 (horizontal)")
        ax.plot(ts["time"], ts["E_cz"] / Ep0, label="E_cz / E_p0 (vertical)")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("kinetic energy / initial potential energy (-)")
        ax.set_title(f"column collapse: {_label(meta)}", fontsize=9)
        ax.legend()
        _save(fig, os.path.join(run_dir, "energy.png"))
        column_snapshots(run_dir, meta, snaps)


def force_chains(run_dir, meta, snaps):
    """Normal-force network projected on the x-z plane; line width by force magnitude."""
    keys = sorted(k for k in snaps.files if k.startswith("pair_fn_"))
    if len(keys) < 2:
        return
    # the scene's focus time (early loading / just after touchdown), else the second snapshot
    tag = f"{int(snaps['focus_row']):05d}" if "focus_row" in snaps.files else keys[1][len("pair_fn_"):]
    pos, fn = snaps[f"pos_{tag}"], snaps[f"pair_fn_{tag}"]
    i, j = snaps[f"pair_i_{tag}"], snaps[f"pair_j_{tag}"]
    radii = snaps["radii"]
    keep = (j < len(pos)) & (fn > 0)
    i, j, fn = i[keep], j[keep], fn[keep]
    fig, ax = plt.subplots(figsize=(5, 5))
    for x, z, r in zip(pos[:, 0], pos[:, 2], radii):
        ax.add_patch(plt.Circle((x * 1e3, z * 1e3), r * 1e3, fill=False, lw=0.3, color="0.7"))
    if len(fn):
        segs = np.stack([pos[i][:, [0, 2]], pos[j][:, [0, 2]]], axis=1) * 1e3
        lw = 0.3 + 4.0 * fn / fn.max()
        ax.add_collection(LineCollection(segs, linewidths=lw, colors="firebrick"))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("z (mm)")
    t = float(snaps[f"time_{tag}"]) * 1e3
    ax.set_title(f"normal-force chains at t = {t:.3g} ms\n(line width by force, max "
                 f"{fn.max() if len(fn) else 0:.2g} N)", fontsize=9)
    _save(fig, os.path.join(run_dir, "force_chains.png"))


def column_snapshots(run_dir, meta, snaps):
    """Side view of the collapse at several times, grains coloured by speed."""
    tags = sorted(k[len("pos_"):] for k in snaps.files if k.startswith("pos_"))
    fixed = snaps["fixed"]
    radii = snaps["radii"]
    vmax = max(float(np.max(np.linalg.norm(snaps[f"vel_{t}"][~fixed], axis=1))) for t in tags) or 1.0
    x_hi = max(float(np.max(snaps[f"pos_{t}"][~fixed, 0] + radii[~fixed])) for t in tags)
    z_hi = max(float(np.max(snaps[f"pos_{t}"][~fixed, 2] + radii[~fixed])) for t in tags)
    ncol = 3
    nrow = int(np.ceil(len(tags) / ncol))
    xw = 1e3 * x_hi * 1.1 + 2.0
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 3.2 * nrow * (z_hi * 1e3 + 2) / xw + 0.8),
                             sharex=True, sharey=True, squeeze=False)
    for ax, t in zip(axes.ravel(), tags):
        pos, vel = snaps[f"pos_{t}"], snaps[f"vel_{t}"]
        sp = np.linalg.norm(vel, axis=1)
        ax.scatter(pos[fixed, 0] * 1e3, pos[fixed, 2] * 1e3, s=2, c="0.6")
        sc = ax.scatter(pos[~fixed, 0] * 1e3, pos[~fixed, 2] * 1e3, s=6, c=sp[~fixed],
                        cmap="viridis", vmin=0, vmax=vmax)
        ax.set_aspect("equal")
        ax.set_title(f"t = {float(snaps[f'time_{t}']) * 1e3:.0f} ms", fontsize=8)
    for ax in axes.ravel()[len(tags):]:
        ax.set_visible(False)
    axes[0, 0].set_xlim(-1.0, xw)     # the grains, not the whole bed
    for ax in axes[:, 0]:
        ax.set_ylabel("z (mm)")
    for ax in axes[-1, :]:
        ax.set_xlabel("x (mm)")
    fig.colorbar(sc, ax=axes, label="speed (m/s)", shrink=0.8)
    fig.suptitle(f"column collapse, {_label(meta)}", fontsize=9)
    _save(fig, os.path.join(run_dir, "snapshots.png"))
