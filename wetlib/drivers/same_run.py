"""A study row that is the same run as a done row of a study file is copied from it, not run.

Sweeps overlap: the rolling-resistance study's mu_r = 0 rows are the collapse study's dry runout
rows under other ids (18 of its 54 rows), and a user's sweep often repeats a paper row as its
baseline. What a row's run is made of is what `study.row_spec` and
`run_scene` are given: the scene, the scene's arguments, the parameters and the engine, with
the model version that the row hash also holds (its bump marks a change of results). The
engines are deterministic (the same bits on any thread count), so two rows equal in all of
these give the same files; `tests/test_same_run.py` runs such a pair and compares their bytes.

The run key is a digest of these with every default filled in and every number a float: a row
that writes mu_r = 0 and one that leaves it out have one key; so have bridge_every = 10 and 1
on a dry row, where `study.row_params` drops it. Parameters of law parts a run leaves out stay
in the key: equal keys are enough for one run, not needed for it.

A done row lends its run only where today's code gives its bits: it ran from a clean commit
(no `+dirty`) that descends from BITS_SINCE, with today's numpy and numba. BITS_SINCE is the
last commit that changed every run's bits without a model-version bump (the portable
arithmetic: packings and runs changed at round-off and then chaotically); the rows before it
are still done by their hash (their results stand as measured), but a run today would give
other bits (strength/n1000 from before it and capillary_law/exponential_g072_s0 after it, one
key, differ in their final stress as two packings do), so they lend nothing. Without git's
history nothing is lent. The copy holds the files as the done row's run wrote them, its columns
as of its commit (`python3 -m wetlib.drivers.study restamp NAME` adds a measure made since).

The copy is the done row's directory, its regular files only (no link is followed or copied),
written under a temporary name and renamed into place, and its summary stamped for the new row
(its row hash and stamp, so that the row is done by content) with `same_run_as` naming where it
came from. params.json stays as the run wrote it: its command, commit and row say what ran.
`--again` runs the row instead.
"""
from __future__ import annotations

import glob
import hashlib
import inspect
import json
import os
import re
import shutil
import subprocess
import sys

from . import study, study_file
from ..errors import ParameterError


BITS_SINCE = "0f19d9b"     # "the same bits on every x86-64 CPU" (issue 41, item 6)


def history_known() -> bool:
    """Whether git's history holds BITS_SINCE (a shallow clone may not: nothing is lent)."""
    try:
        r = subprocess.run(["git", "-C", study_file.ROOT, "cat-file", "-e", f"{BITS_SINCE}^{{commit}}"],
                           capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return False
    return r.returncode == 0


def lendable(run_dir) -> bool:
    """Whether today's code gives the bits of this done row's run (module docstring)."""
    import numba
    import numpy
    if os.path.islink(run_dir):
        return False          # a row directory is written in place, never a link to elsewhere
    try:
        with open(os.path.join(run_dir, "params.json")) as f:
            meta = json.load(f)
        commit, v = meta["git_commit"], meta["versions"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    if (not isinstance(commit, str) or not re.fullmatch(r"[0-9a-f]{40}", commit)
            or v.get("numpy") != numpy.__version__ or v.get("numba") != numba.__version__):
        return False
    try:
        r = subprocess.run(["git", "-C", study_file.ROOT, "merge-base", "--is-ancestor",
                            BITS_SINCE, commit], capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return False
    return r.returncode == 0


def _floats(x):
    """Numbers as floats, through dicts and lists (0 and 0.0 are one value in a key)."""
    if isinstance(x, dict):
        return {k: _floats(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_floats(v) for v in x]
    if isinstance(x, int) and not isinstance(x, bool):
        return float(x)
    return x


def run_key(row, backend) -> str:
    """The digest of what one row's run is made of (module docstring)."""
    from .. import MODEL_VERSION, scenes
    be = row["backend"] or backend
    scene_args = {name: p.default for name, p in
                  inspect.signature(scenes.SCENES[row["scene"]]).parameters.items()
                  if name != "params"}
    scene_args.update(row["scene_kwargs"])
    text = json.dumps({"scene": row["scene"], "scene_args": _floats(scene_args),
                       "params": _floats(study.row_params(row, be).to_dict()), "backend": be,
                       "model_version": MODEL_VERSION}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def study_files(also=()):
    """The study files whose rows can be copied from: the package's (studies/*.toml), then
    `also` (the row's own file, where it is a user's)."""
    paths = sorted(glob.glob(os.path.join(study_file.PACKAGE_STUDIES, "*.toml")))
    return paths + [os.path.abspath(p) for p in also if os.path.abspath(p) not in paths]


_KEYED = {}     # (file, quick, its tables' mtimes) -> [(study, row id, directory, row, engine, key)]


def _keyed_rows(path, quick):
    """Every row of one study file with its run key, read once a process while the file and
    its tables are unchanged (a plan asks for each of its rows)."""
    package = os.path.dirname(path) == os.path.abspath(study_file.PACKAGE_STUDIES)
    tables = study.tables_dir() if package else os.path.dirname(path)
    try:
        stamp = (path, quick, tables, os.stat(path).st_mtime_ns,
                 max((e.stat().st_mtime_ns for e in os.scandir(tables) if e.name.endswith(".csv")),
                     default=0))
    except OSError:
        return []
    if stamp not in _KEYED:
        try:
            st = study_file.read(path, quick, rows_dir=tables if package else None)
        except ParameterError:
            return []     # a file under edit cannot lend rows; it is not this row's error
        _KEYED[stamp] = [(st.name, rid, st.row_dir(rid), row, row["backend"] or st.backend,
                          run_key(row, st.backend)) for rid, row in st.rows.items()]
    return _KEYED[stamp]


def done_twin(row, backend, quick, run_dir, also=()):
    """(study name, row id, its directory) of the first done and lendable row, other than
    run_dir, whose run key is this row's; None where there is none."""
    key = run_key(row, backend)
    here = os.path.realpath(run_dir)
    for path in study_files(also):
        for name, rid, d, other, be, other_key in _keyed_rows(path, quick):
            if (other_key == key and os.path.realpath(d) != here
                    and study.run_state(d, other, be)[0] == "done" and lendable(d)):
                return name, rid, d
    return None


def _copy_files(src, dst):
    """The regular files and folders of src into dst; a link or anything else is left out."""
    for entry in os.scandir(src):
        to = os.path.join(dst, entry.name)
        if entry.is_dir(follow_symlinks=False):
            os.mkdir(to)
            _copy_files(entry.path, to)
        elif entry.is_file(follow_symlinks=False):
            shutil.copyfile(entry.path, to, follow_symlinks=False)


def copy_twin(row, backend, quick, run_dir, also=(), stream=None) -> bool:
    """Copy the row's run from a done row with its run key (module docstring); False where
    there is none (the row must run)."""
    from ..run import rundir
    twin = done_twin(row, backend, quick, run_dir, also)
    if twin is None:
        return False
    name, rid, src = twin
    be = row["backend"] or backend
    with rundir.exclusive(run_dir):
        tmp = rundir.make_tmp(run_dir)
        try:
            _copy_files(src, tmp)
            with open(os.path.join(src, "summary.json")) as f:
                summary = json.load(f)
            summary.update(study.content_stamp(row, be),
                           same_run_as={"study": name, "row": rid, "run_key": run_key(row, backend)})
            rundir.write_json(os.path.join(tmp, "summary.json"), summary)
            rundir.commit(tmp, run_dir)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    print(f"row {os.path.basename(run_dir)}: the same run as {name}/{rid} (done; run key "
          f"{run_key(row, backend)}): copied from {src}, not run again (--again runs it)",
          file=stream or sys.stderr, flush=True)
    return True
