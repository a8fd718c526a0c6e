"""`./wetdem study plan|run|status|figure|submit FILE`: any study file (study_file.py), here,
through make or on Slurm.

- plan: every row, done, stale or missing (and why), its grains and steps, and the estimated
  run time of what is left: core-hours, and the wall time at -j N. The estimate is the engine's
  measured cost (results/bench/bench.csv, `make bench`) times each row's grains and steps and
  its kind's cost factor (scene_costs.py: measured on the committed rows), plus a per-step and
  a per-row overhead measured at small sizes (below).
- run -j N: the rows not done, N at a time, each under its lock with its log appended (the
  command Slurm's tasks run), resumable from checkpoints; then the figures.
- status, submit: as the paper's studies (slurm.py); figure: the generic figures.
"""
from __future__ import annotations

import csv
import os
import subprocess
import sys
import time

from . import same_run, scene_costs, slurm, study, study_file
from ..errors import ParameterError

BENCH_CSV = os.path.join(study_file.ROOT, "results", "bench", "bench.csv")
# What the bench's 1000-grain rate leaves out, measured here (2026-12-22, 2-core machine) on
# `./wetdem run compression --n 20 --strain 0.05` and `impact --n 20 --duration 2e-3`:
# - seconds a step costs whatever the grain count (fast 14.6 us a step at 20 grains against
#   0.3 us x 20 from the rate; reference 606 us; YADE 91 us);
# - seconds an output row's measures cost (the impact's fragments: 0.56 s for 201 rows
#   against 0.39 s of steps);
# - seconds a study row costs outside its loop (start-up, the packing from its cache, the
#   row's own figures): 3.5 s of a 4.3 s fast row (`study run FILE --row R`), YADE 2.2 s
#   more to start;
# - the study's figures at the end of `run`: 2.9 s for the 8-row tiny study.
STEP_S = {"fast": 1.0e-5, "reference": 5.6e-4, "yade": 6.5e-5}
OUTPUT_ROW_S = 8e-4
ROW_S = {"fast": 3.4, "reference": 3.4, "yade": 5.6}
FIGURES_S = 3.0


def throughput(backend, wet, bridge_every=1):
    """Particle-steps a second of one engine on one core, from results/bench/bench.csv (None
    where the bench has no such row)."""
    # the bench's rows of this engine on the 1000-grain aggregate, one thread, as runs are
    # (energy budget on); of those, the one with the largest bridge_every up to the run's
    prefix = "aggregate_wet" if wet else "aggregate_dry"
    best = None
    try:
        with open(BENCH_CSV, newline="") as f:
            for r in csv.DictReader(f):
                k = int(r["bridge_every"])
                if (r["backend"] == backend and r["case"].startswith(prefix)
                        and r["packing"] == "scene" and r["threads"] == "1"
                        and r["energy_budget"] == "True" and k <= bridge_every
                        and (best is None or k > best[0])):
                    best = (k, float(r["particle_steps_per_s"]))
    except (OSError, KeyError, ValueError):
        return None
    return best[1] if best else None


def estimate_s(grains, steps, backend, wet, bridge_every=1, output_rows=0, factor=1.0):
    """Estimated seconds of a row's loop: steps x (per-step overhead + grains / rate) x the
    scene's cost factor (scene_costs.py: the bench's aggregate is not every scene), and the
    output rows' measures."""
    rate = throughput(backend, wet, bridge_every) or slurm.THROUGHPUT[backend]
    return factor * steps * (STEP_S[backend] + grains / rate) + output_rows * OUTPUT_ROW_S


def _row_estimate(row, backend, spec=None):
    """(grains, steps, loop seconds) of one row; its packing is built (or read from the cache)
    unless its scene `spec` is given."""
    from ..physics import law
    from ..run.runner import output_grid
    be = row["backend"] or backend
    spec = spec or study.row_spec(row, backend)
    k_out, n_rows = output_grid(spec)
    grains, steps = len(spec.radii), k_out * n_rows
    wet = not spec.params.liquid.is_dry
    cost = scene_costs.factor(row["scene"], be, wet, law.needed(spec.params), grains)
    return grains, steps, estimate_s(grains, steps, be, wet, spec.params.numerics.bridge_every,
                                     n_rows, cost)


def states(st, backend):
    """{id: (state, why)} of every row (study.run_state: done by content)."""
    return {rid: study.run_state(st.row_dir(rid), row, row["backend"] or backend)
            for rid, row in st.rows.items()}


def _todo(st, backend, stale):
    return [rid for rid, (s, _) in states(st, backend).items()
            if s == "missing" or (stale and s == "stale")]


def wall_time(seconds, jobs):
    """The wall time of these rows on `jobs` cores, longest first (as run -j hands them out)."""
    lanes = [0.0] * max(1, jobs)
    for s in sorted(seconds, reverse=True):
        lanes[lanes.index(min(lanes))] += s
    return max(lanes)


def study_wall_time(est, jobs):
    """`run -j jobs` of the rows estimated in `est`: the rows, then the study's figures."""
    return wall_time(est.values(), jobs) + (FIGURES_S if est else 0.0)


def plan(st, backend=None, jobs=1, stale=False, stream=sys.stdout, cached_only=False):
    """Print the rows and the estimate of what is left; returns {id: estimated seconds}.

    An estimate needs the row's packing (its grains, and a column's height sets its duration).
    A packing not in the cache is built first, which is a simulation (minutes for thousands of
    grains, hours for a 12 000-grain column): each is said before it starts. With cached_only
    nothing is built: such a row is estimated from a stand-in of its packing at its nominal
    size (packing.Nominal), marked "~", with a bound on its packing's build, and left out of
    the returned estimates."""
    from ..scenes import packing
    backend = backend or st.backend
    marks = states(st, backend)
    todo = _todo(st, backend, stale)
    print(f"study {st.name} ({st.scene}{', QUICK' if st.quick else ''}): {len(st.rows)} rows, "
          f"results in {st.results}", file=stream)
    print(f"{'row':32s} {'state':8s} {'engine':9s} {'grains':>7s} {'steps':>10s} {'estimate':>10s}  why",
          file=stream)
    if not cached_only:
        _say_builds(st, backend, todo, stream)
    est, unbuilt, first_needed, copies = {}, {}, {}, []
    for rid, row in st.rows.items():
        state, why = marks[rid]
        be = row["backend"] or backend
        cells = ["", "", ""]
        twin = same_run.done_twin(row, backend, st.quick, st.row_dir(rid), also=(st.path,)) \
            if rid in todo else None
        if twin:
            copies.append(rid)
            cells[2] = "copy"
            why = f"the same run as {twin[0]}/{twin[1]} (done): copied, not run"
        elif rid in todo:
            def say(kind, spec, rid=rid):
                print(f"  (row {rid}: building its {kind} packing first, a simulation; it is "
                      "cached for the run. --cached-only skips it)", file=stream, flush=True)
            nominal = packing.Nominal()
            try:
                with packing.on_cache_miss(nominal if cached_only else say):
                    grains, steps, loop = _row_estimate(row, backend)
            except ParameterError as exc:
                why = f"refused: {exc}"
            else:
                row_s = loop + ROW_S[be]
                cells = [str(grains), str(steps), _human(row_s)]
                if nominal.builds:
                    build_s, why = _builds(rid, nominal.builds, first_needed)
                    unbuilt[rid] = (row_s, build_s)
                    cells[2] = "~" + cells[2]
                else:
                    est[rid] = row_s
        print(f"{rid:32s} {state:8s} {be:9s} {cells[0]:>7s} {cells[1]:>10s} {cells[2]:>10s}  {why}",
              file=stream)
    total = sum(est.values())
    print(f"to run: {len(est)} row(s), {total / 3600:.3g} core-hours; wall time at -j {jobs}: "
          f"{_human(study_wall_time(est, jobs))} (each engine's cost per particle-step from "
          f"{os.path.relpath(BENCH_CSV, study_file.ROOT)} times the kind of row's measured factor in "
          f"{os.path.relpath(scene_costs.CSV, study_file.ROOT)}, plus the per-step and per-row "
          "overheads in study_commands.py)", file=stream)
    if copies:
        print(f"to copy: {len(copies)} row(s), the same runs as done rows (seconds each)",
              file=stream)
    if unbuilt:
        rows_s = sum(r for r, _ in unbuilt.values())
        build_s = sum(b for _, b in unbuilt.values())
        print(f"not built: {len(unbuilt)} row(s) whose packings are not in the cache: about "
              f"{rows_s / 3600:.3g} core-hours at their nominal size, and about {build_s / 3600:.3g} "
              "core-hours building their packings, each at its step bound (plan without "
              "--cached-only builds them, then estimates their rows exactly)", file=stream)
    return est


def _say_builds(st, backend, todo, stream):
    """Before a plan builds packings: how many, and about how long at their step bounds (from
    stand-ins, nothing built), so that a long one can be stopped before it starts."""
    from ..scenes import packing
    nominal = packing.Nominal()
    for rid in todo:
        try:
            with packing.on_cache_miss(nominal):
                study.row_spec(st.rows[rid], backend)
        except ParameterError:
            pass                      # the row is refused in its own line below
    builds = {b[1]: b for b in nominal.builds}     # a packing rows share, once
    if builds:
        print(f"building {len(builds)} packing(s) first, about {_human(_build_s(builds.values()))} "
              "at their step bounds (each is cached for the runs; --cached-only plans without "
              "building)", file=stream, flush=True)


def _build_s(builds):
    """Seconds of these packing builds (packing.Nominal's records) at their step bounds, at
    the building engine's bench rate."""
    from ..scenes import packing
    return sum(estimate_s(g, k, packing.builder_name(), wet) for _, _, g, k, wet in builds)


def _builds(rid, builds, first_needed):
    """(seconds, why) of the packing builds a row needs (packing.Nominal's records). A packing
    that rows share (one seed's dry deposit) is built once: counted for the first row that
    needs it (first_needed: key -> row, filled here)."""
    mine = [b for b in builds if b[1] not in first_needed]
    first_needed.update({b[1]: rid for b in mine})
    build_s = _build_s(mine)
    said = [f"{kind} {g} grains, at most {k} steps" for kind, _, g, k, _ in mine]
    said += [f"{kind} built for row {first_needed[key]}"
             for kind, key, *_ in builds if first_needed[key] != rid]
    return build_s, (f"packing not built: the row at its nominal size, and its build about "
                     f"{_human(build_s)} more ({'; '.join(said)})")


def _human(s):
    return f"{s:.2g} s" if s < 10 else f"{s:.0f} s" if s < 120 else f"{s / 60:.0f} min" if s < 7200 else f"{s / 3600:.1f} h"


def run(st, backend=None, jobs=1, threads=1, stale=False, stream=sys.stdout):
    """Run the rows not done, `jobs` at a time (each the command Slurm runs: its lock, its log
    appended), then draw the figures. Returns 0, or 1 naming the rows that failed."""
    backend = backend or st.backend
    if jobs < 1:
        raise ParameterError(f"-j = {jobs}: at least 1")
    todo = _todo(st, backend, stale)
    os.makedirs(st.results, exist_ok=True)
    cmd = slurm._row_command(st, backend, threads)
    running, failed = {}, []
    t0 = time.perf_counter()
    while todo or running:
        while todo and len(running) < jobs:
            rid = todo.pop(0)
            print(f"study {st.name}: row {rid} -> {os.path.join(st.results, rid + '.log')}",
                  file=stream, flush=True)
            running[rid] = subprocess.Popen(["sh", "-c", cmd], cwd=study_file.ROOT,
                                            env=dict(os.environ, ROW=rid))
        for rid, p in list(running.items()):
            if p.poll() is not None:
                del running[rid]
                if p.returncode == 75:
                    print(f"study {st.name}: row {rid} is running elsewhere (its lock is held)",
                          file=stream)
                elif p.returncode != 0:
                    failed.append(rid)
                    print(f"study {st.name}: row {rid} FAILED (exit {p.returncode}): "
                          f"{_last_line(os.path.join(st.results, rid + '.log'))}", file=stream)
        time.sleep(0.1)
    print(f"study {st.name}: rows run in {time.perf_counter() - t0:.1f} s", file=stream)
    figure(st, backend, stream)
    if failed:
        print(f"study {st.name}: {len(failed)} row(s) failed: {' '.join(failed)}", file=stream)
        return 1
    return 0


def _last_line(log):
    try:
        with open(log, errors="replace") as f:
            lines = [ln.strip() for ln in f if ln.strip()]
        return lines[-1] if lines else f"{log} is empty"
    except OSError:
        return f"no log at {log}"


def run_one(st, rid, backend=None, again=False):
    """One row, in this process (the command run -j and Slurm give each row). A done row runs
    only `again`; a row that is the same run as a done row is copied from it (same_run.py)."""
    from ..run.resources import check_memory
    backend = backend or st.backend
    if rid not in st.rows:
        raise ParameterError(f"row = {rid!r} is not a row of {st.path}")
    row = st.rows[rid]
    be = row["backend"] or backend
    if not again and study.run_state(st.row_dir(rid), row, be)[0] == "done":
        print(study.done_line(st.name, rid), file=sys.stderr)
        return None
    if not again and same_run.copy_twin(row, backend, st.quick, st.row_dir(rid), also=(st.path,)):
        return None
    check_memory(row["scene_kwargs"].get("n"), be)
    spec = study.row_spec(row, backend)          # built once: the estimate's and the run's
    grains, steps, loop = _row_estimate(row, backend, spec)
    print(f"== study {st.name}: row {rid} on {be}, {time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime())}"
          f" UTC, estimate {loop:.3g} s", file=sys.stderr, flush=True)
    return study.run_row(row, backend, st.row_dir(rid),
                         {"study": st.name, "study_file": os.path.abspath(st.path), "row": rid,
                          "quick": st.quick}, extra_summary={"estimate_s": loop}, spec=spec)


def figure(st, backend=None, stream=sys.stdout):
    from . import study_figures
    for path in study_figures.draw(st, backend or st.backend):
        print(f"study {st.name}: {path}", file=stream)
    return 0
