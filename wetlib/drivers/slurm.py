"""Study tables on a Slurm cluster: the rows not done, as job arrays, and their state.

    ./wetdem study submit FILE [--quick] [--backend B] [--partition P] [--account A] [--dry-run]
    ./wetdem study status FILE [--quick] [--backend B]
    (the paper's studies: python3 -m wetlib.drivers.study submit|status NAME ...)

A row is defined once, by its study file (study_file.py); "done" is decided as for make, by the
hash in its summary.json. A submission writes one sbatch script: one array task a row, each
running exactly the command make runs for that row, with its log in the row's usual log file.
Rows are grouped into arrays by their resource request (time and memory from a cost estimate),
and a dependent job redraws the study's figures when every array has finished.

Each submitted row leaves a marker, `<row>.slurm` beside its log, naming its job; a row whose
job is still queued or running is not submitted again, and each task holds an exclusive lock on
`<row>.lock` while it runs (`flock`), so two submissions never run one row twice at once. A
row whose job has left the queue without a done summary is failed: resubmitting submits it
again, with the missing ones and nothing else.
"""
from __future__ import annotations

import fcntl
import json
import math
import os
import shlex
import subprocess
import sys
import time

from . import same_run, study
from ..errors import ParameterError
from ..run.rundir import write_json

PY = "/usr/bin/python3"
# particle-steps per second on one core, 1000-grain wet aggregate (make bench, results/bench/):
# fast 2.3e6, YADE k = 1 3.5e5 (k = 10 1.1e6), reference 5.4e5. The estimate takes the slower
# end (a dry or small scene runs faster), and the request MARGIN x that, at least MIN_MINUTES.
THROUGHPUT = {"fast": 1.4e6, "yade": 3.0e5, "reference": 4.0e5}
MARGIN = 3.0
MIN_MINUTES = 10
# memory: the interpreter with YADE or numba loaded, plus a few kB a grain (peak RSS of the
# 100 k-grain bench row: 0.85 kB a grain on the fast engine; YADE keeps more per body)
BASE_MB, KB_PER_GRAIN = 1024, 8
TIME_TIERS_MIN = (10, 30, 60, 120, 240, 480, 960, 1440, 2880, 5760)


def row_cost(row, backend):
    """(grains, steps) of a row: its scene is built as the run builds it (packings are cached,
    so the first estimate on a machine may build them)."""
    from ..run.runner import output_grid
    spec = study.row_spec(row, backend)
    k_out, n_rows = output_grid(spec)
    return len(spec.radii), k_out * n_rows


def request(grains, steps, backend):
    """(minutes, megabytes) to ask for: MARGIN x the estimated run time, on a tier."""
    minutes = MARGIN * grains * steps / THROUGHPUT[backend] / 60.0
    tier = next((t for t in TIME_TIERS_MIN if t >= max(minutes, MIN_MINUTES)), TIME_TIERS_MIN[-1])
    mb = BASE_MB + math.ceil(grains * KB_PER_GRAIN / 1024)
    return tier, int(256 * math.ceil(mb / 256))


def _paper_driver(st):
    """One of the paper's four studies, whose rows and figures wetlib.drivers.study runs; the
    other package study files (studies/*.toml) run as any study file, their results committed
    under results/studies[_quick]/NAME all the same."""
    from .study import STUDIES
    return st.is_package and st.name in STUDIES


def run_command(st, backend, threads):
    """The command that runs one row of study `st`, the row id left as $ROW (make's, for the
    paper's studies)."""
    quick = " --quick" if st.quick else ""
    if _paper_driver(st):
        return (f'{shlex.quote(PY)} -m wetlib.drivers.study run {st.name} "$ROW" --backend {backend} '
                f"--threads {threads}{quick}")
    return (f'{shlex.quote(PY)} -m wetlib study run {shlex.quote(st.path)} --row "$ROW" '
            f"--results {shlex.quote(st.results)} --backend {backend} --threads {threads}{quick}")


def figure_command(st):
    quick = " --quick" if st.quick else ""
    if _paper_driver(st):
        return f"{shlex.quote(PY)} -m wetlib.drivers.study figure {st.name}{quick}"
    return (f"{shlex.quote(PY)} -m wetlib study figure {shlex.quote(st.path)} "
            f"--results {shlex.quote(st.results)}{quick}")


def _row_command(st, backend, threads):
    """The row's command under its lock, appending to its log (Slurm's tasks, `study run -j`)."""
    base = shlex.quote(st.results)    # every path quoted: spaces, $, quotes
    run = run_command(st, backend, threads)
    log = f'{base}/"$ROW".log'
    # the lock: one run of a row at a time, whoever started it; busy -> exit 75, log untouched.
    # The log is appended to: a resumed row keeps the lines of its earlier stretches.
    return (f'flock -n -E 75 {base}/"$ROW".lock '
            f'sh -c {shlex.quote(run + " >> " + log + " 2>&1")}')


def _directive_path(path):
    """A path in an #SBATCH line (sbatch reads these lines itself, no shell): in double quotes,
    which sbatch strips; a path holding a double quote or a newline cannot be said there."""
    if '"' in path or "\n" in path:
        raise ParameterError(f"results path {path!r}: holds a double quote or a newline, which "
                             "an #SBATCH line cannot carry (set WETLIB_RESULTS to another folder)")
    return f'"{path}"'


def script(st, backend, threads, groups, partition=None, account=None):
    """The sbatch scripts, one per resource group: {(minutes, mb): [row ids]} -> [text]."""
    root = study.ROOT
    base = st.results
    name, quick = st.name, st.quick
    out = []
    for (minutes, mb), rows in sorted(groups.items()):
        lines = ["#!/bin/bash",
                 f"#SBATCH --job-name=wetdem-{name}{'-quick' if quick else ''}",
                 f"#SBATCH --array=0-{len(rows) - 1}",
                 f"#SBATCH --time={minutes}",
                 f"#SBATCH --mem={mb}M",
                 f"#SBATCH --cpus-per-task={threads}",
                 f"#SBATCH --output={_directive_path(os.path.join(base, '.slurm', '%A_%a.out'))}"]
        if partition:
            lines.append(f"#SBATCH --partition={partition}")
        if account:
            lines.append(f"#SBATCH --account={account}")
        lines += ["# site set-up (modules, environment) goes here",
                  f"cd {shlex.quote(root)}",
                  f"export OMP_NUM_THREADS={threads}",
                  f"ROWS=({' '.join(rows)})",
                  'export ROW=${ROWS[$SLURM_ARRAY_TASK_ID]}',
                  _row_command(st, backend, threads),
                  "rc=$?",
                  '[ $rc -eq 75 ] && echo "row $ROW: running elsewhere (its lock is held); not run twice"',
                  "exit $rc", ""]
        out.append("\n".join(lines))
    return out


def _sbatch(args, text=None):
    r = subprocess.run(["sbatch", "--parsable", *args], input=text, capture_output=True, text=True)
    if r.returncode != 0:
        raise ParameterError(f"sbatch failed: {r.stderr.strip()}")
    return r.stdout.strip().split(";")[0]


def queued_jobs():
    """{job id: state} of every job Slurm still knows (queued, running, completing)."""
    r = subprocess.run(["squeue", "-h", "-r", "-o", "%i %T"], capture_output=True, text=True)
    if r.returncode != 0:
        raise ParameterError(f"squeue failed: {r.stderr.strip()}")
    return dict(line.split() for line in r.stdout.splitlines() if line.strip())


def _marker(st, rid):
    return os.path.join(st.results, f"{rid}.slurm")


def _read_marker(st, rid):
    try:
        with open(_marker(st, rid)) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def slurm_state(st, rid, backend, queue):
    """('done' | 'running' | 'pending' | 'failed' | 'stale' | 'missing', detail) of a row."""
    state, why = study.run_state(st.row_dir(rid), st.rows[rid], backend)
    if state == "done":
        return state, why
    m = _read_marker(st, rid)
    if m is None:
        return state, why
    job = m["job"]
    if job in queue:
        return ("running" if queue[job] in ("RUNNING", "COMPLETING") else "pending"), f"job {job}"
    log = os.path.join(st.results, f"{rid}.log")
    tail = ""
    if os.path.exists(log):
        with open(log, errors="replace") as f:
            tail = " | ".join(line.strip() for line in f.readlines()[-3:] if line.strip())
    return "failed", f"job {job}: {tail or 'no log (see ' + m.get('slurm_out', '.slurm/') + ')'}"


def _here(st, rid, row, backend, state, why):
    """A row missing as Slurm sees it, as this machine sees it: running when a `study run`
    here holds its lock, and how far its packing's build has come (a 12 000-grain column
    builds for hours before its run begins)."""
    from ..scenes import packing
    if _lock_held(os.path.join(st.results, f"{rid}.lock")):
        state = "running"
        why = "here (its lock is held)" + ("; " + why if why != "no summary.json" else "")
    nominal = packing.Nominal()
    try:
        with packing.on_cache_miss(nominal):       # its packing's keys, nothing built
            study.row_spec(row, backend)
    except ParameterError:
        return state, why
    built = [p for p in (packing.build_progress(kind, key) for kind, key, *_ in nominal.builds) if p]
    return state, "; ".join([why] + built)


def _lock_held(path):
    """Whether another process holds this flock (a shared lock cannot be had)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


def _refused(st, rid, exc):
    """A row whose scene refuses its arguments: its log holds the message, its marker no job."""
    log = os.path.join(st.results, f"{rid}.log")
    with open(log, "a") as f:          # appended: the lines of earlier stretches stay
        f.write(f"error: {exc}\n")
    write_json(_marker(st, rid), {"job": "not-submitted", "submitted": time.time()})


def submit(st, backend=None, threads=1, partition=None, account=None, dry_run=False,
           stream=sys.stdout):
    """Submit the rows of study `st` (study_file.Study, its table checked whole) not done and
    not queued; returns the job ids (empty: nothing to do)."""
    import fcntl
    backend = backend or st.backend
    name, base, rows = st.name, st.results, st.rows
    os.makedirs(os.path.join(base, ".slurm"), exist_ok=True)
    with open(os.path.join(base, ".slurm", "submit.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)      # two submissions at once: one after the other
        queue = {} if dry_run else queued_jobs()
        todo = []
        for rid, row in rows.items():
            state, why = slurm_state(st, rid, row["backend"] or backend, queue)
            if state in ("missing", "failed"):
                todo.append(rid)
            elif state in ("running", "pending"):
                print(f"study {name}: row {rid} is {state} ({why}): not submitted again", file=stream)
        if not todo:
            print(f"study {name}: nothing to submit", file=stream)
            return []
        groups = {}
        for rid in todo:
            be = rows[rid]["backend"] or backend
            twin = same_run.done_twin(rows[rid], backend, st.quick, st.row_dir(rid), also=(st.path,))
            if twin:            # the same run as a done row: copied here in seconds, no job
                if dry_run:
                    print(f"study {name}: row {rid} is the same run as {twin[0]}/{twin[1]} (done): "
                          "it is copied here, not submitted", file=stream)
                else:
                    same_run.copy_twin(rows[rid], backend, st.quick, st.row_dir(rid),
                                       also=(st.path,), stream=stream)
                continue
            try:
                grains, steps = row_cost(rows[rid], backend)
            except ParameterError as exc:
                # the scene refuses the row's arguments: the run would fail at once. The row
                # is failed (its log says why), and the other rows go on.
                print(f"study {name}: row {rid} not submitted: {exc}", file=stream)
                if not dry_run:
                    _refused(st, rid, exc)
                continue
            groups.setdefault(request(grains, steps, be), []).append(rid)
        if not groups:
            print(f"study {name}: nothing to submit", file=stream)
            return []
        texts = script(st, backend, threads, groups, partition, account)
        if dry_run:
            for t in texts:
                print(t, file=stream)
            return []
        jobs = []
        for ((minutes, mb), ids), text in zip(sorted(groups.items()), texts):
            job = _sbatch([], text)
            jobs.append(job)
            for k, rid in enumerate(ids):
                write_json(_marker(st, rid),
                                        {"job": f"{job}_{k}", "submitted": time.time(),
                                         "slurm_out": os.path.join(base, ".slurm", f"{job}_{k}.out")})
            print(f"study {name}: job {job}, {len(ids)} row(s) ({minutes} min, {mb} MB each): "
                  f"{' '.join(ids)}", file=stream)
        fig = [f"--job-name=wetdem-{name}-figures", f"--dependency=afterany:{':'.join(jobs)}",
               f"--output={os.path.join(base, '.slurm', 'figures_%j.out')}", "--time=30"]   # argv: no quotes
        fig += [f"--partition={partition}"] if partition else []
        fig += [f"--account={account}"] if account else []
        cmd = f"cd {shlex.quote(study.ROOT)} && {figure_command(st)}"
        jobs.append(_sbatch(fig + ["--wrap", cmd]))
        print(f"study {name}: job {jobs[-1]} redraws the figures after them", file=stream)
        return jobs


def status(st, backend=None, stream=sys.stdout):
    """Every row's state (done, running, pending, failed with its log's last lines, stale,
    missing) and the counts; rows never submitted read as make sees them."""
    backend = backend or st.backend
    rows, name, quick = st.rows, st.name, st.quick
    queue = {}
    if any(os.path.exists(_marker(st, rid)) for rid in rows):
        try:
            queue = queued_jobs()
        except (ParameterError, OSError):
            pass           # no Slurm here: the markers' jobs read as finished
    counts = {}
    for rid, row in rows.items():
        state, why = slurm_state(st, rid, row["backend"] or backend, queue)
        if state == "missing":
            state, why = _here(st, rid, row, backend, state, why)
        counts[state] = counts.get(state, 0) + 1
        print(f"{rid:20s} {state:8s} {why}", file=stream)
    print(f"{name}{' (QUICK)' if quick else ''}: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())),
          file=stream)
    return counts
