"""A row that is the same run as a done row is copied from it, not run (drivers/same_run.py):
the key on the committed tables, the bits behind it, and the copy."""
import collections
import gzip
import io
import json
import os
import shutil

import pandas as pd
import pytest

from wetlib.drivers import same_run, slurm, study, study_commands, study_file

COLLAPSE = os.path.join(study_file.PACKAGE_RESULTS, "studies", "collapse")
# columns that every grain's position and velocity feed, computed by code unchanged since
# BITS_SINCE (a measure whose own summation changed since, sigma_zz_interval, is not one)
STATE_COLUMNS = ("time", "E_k", "E_p", "n_contacts", "n_bridges")
# which committed rows lend their runs is read from git's history (same_run.lendable)
needs_history = pytest.mark.skipif(not same_run.history_known(),
                                   reason="git's history lacks BITS_SINCE (a shallow clone)")


def _all_rows(quick):
    """{run key: [(study/row, directory, state)]} over the package's study files."""
    out = collections.defaultdict(list)
    for path in same_run.study_files():
        st = study_file.read(path, quick, rows_dir=study.tables_dir())
        for rid, row in st.rows.items():
            d = st.row_dir(rid)
            state = study.run_state(d, row, row["backend"] or st.backend)[0]
            out[same_run.run_key(row, st.backend)].append((f"{st.name}/{rid}", d, state))
    return out


def test_the_rolling_studys_mu_r_0_rows_are_the_collapse_studys_runout_rows():
    keys = _all_rows(False)
    twins = {}
    for rows in keys.values():
        names = [n for n, _, _ in rows]
        for n in names:
            if n.startswith("rolling_runout/"):
                twins[n] = sorted(m for m in names if m != n)
    same = {n: t for n, t in twins.items() if t}
    # every mu_r = 0 row has exactly its collapse row; no mu_r > 0 row has a twin
    assert len(same) == 18 and all(n.split("/")[1].startswith("mu0_") for n in same)
    assert same["rolling_runout/mu0_a2_s0"] == ["collapse/runout_a2"]
    assert same["rolling_runout/mu0_a8_s1"] == ["collapse/runout_a8_s1"]


@needs_history
def test_only_rows_run_by_todays_arithmetic_lend_their_run(tmp_path):
    # runout_a2 ran at ce188d6 (after the portable arithmetic), runout_a5 at 3c6600b (before)
    assert same_run.lendable(os.path.join(COLLAPSE, "runout_a2"))
    assert not same_run.lendable(os.path.join(COLLAPSE, "runout_a5"))
    # why: one run key before and after BITS_SINCE, two results (docs/reproducibility.md)
    studies = os.path.dirname(COLLAPSE)
    before, after = (os.path.join(studies, r) for r in
                     ("strength/n1000", "capillary_law/exponential_g072_s0"))
    st = study_file.read(os.path.join(study_file.PACKAGE_STUDIES, "capillary_law.toml"))
    strength = study.read_rows("strength", False)
    assert (same_run.run_key(strength["n1000"], "fast")
            == same_run.run_key(st.rows["exponential_g072_s0"], st.backend))
    assert not same_run.lendable(before) and same_run.lendable(after)
    stress = [json.load(open(os.path.join(d, "summary.json")))["final_sigma_zz"] for d in (before, after)]
    assert abs(stress[1] / stress[0] - 1) > 0.01, stress
    # a row directory that is a link lends nothing
    link = os.path.join(str(tmp_path), "row")
    os.symlink(os.path.join(COLLAPSE, "runout_a2"), link)
    assert not same_run.lendable(link)


def _copied(d):
    """A row copied from its twin (same_run_as) is no second run of it."""
    with open(os.path.join(d, "summary.json")) as f:
        return "same_run_as" in json.load(f)


@needs_history
@pytest.mark.parametrize("quick", [False, True])
def test_committed_rows_with_one_key_hold_the_same_bits(quick):
    """The rule's evidence: every two done rows with one run key that lend their runs, each
    run separately (at other commits, under other ids), hold the same values in every state
    column, to the last bit."""
    pairs = 0
    for rows in _all_rows(quick).values():
        done = [(n, d) for n, d, s in rows if s == "done" and same_run.lendable(d)
                and not _copied(d)]
        for (n1, d1), (n2, d2) in zip(done, done[1:]):
            a, b = (pd.read_csv(os.path.join(d, "timeseries.csv.gz")) for d in (d1, d2))
            for col in STATE_COLUMNS:
                if col in a:
                    assert a[col].equals(b[col]), (n1, n2, col)
            pairs += 1
    # full size: six rolling/collapse and six migration/impact pairs; QUICK more
    assert pairs >= 12, pairs


TINY = """[study]
name = "twins"
scene = "impact"
rows = "twins.csv"

[defaults]
n = 20
duration = 2e-3
gamma_s = 0.072
"""
# base and twin: one run written two ways (mu_r left out or 0, seed left out or 0);
# other: mu_r = 0.05, another run
ROWS = "id,mu_r,seed\nbase,,\ntwin,0,0\nother,0.05,\n"


@pytest.fixture
def twins(tmp_path, monkeypatch):
    (tmp_path / "twins.toml").write_text(TINY)
    (tmp_path / "twins.csv").write_text(ROWS)
    # the rows run from this work tree, which may be uncommitted: the rule for what lends its
    # run is the test above's
    monkeypatch.setattr(same_run, "lendable", lambda d: True)
    return study_file.read(str(tmp_path / "twins.toml"))


def _files(d):
    return {n: open(os.path.join(d, n), "rb").read() for n in sorted(os.listdir(d))
            if os.path.isfile(os.path.join(d, n)) and not os.path.islink(os.path.join(d, n))}


def test_a_same_run_is_copied_and_gives_the_bits_a_run_gives(twins, capsys):
    st = twins
    key = same_run.run_key(st.rows["base"], st.backend)
    assert same_run.run_key(st.rows["twin"], st.backend) == key
    assert same_run.run_key(st.rows["other"], st.backend) != key
    study_commands.run_one(st, "base")
    base, twin = st.row_dir("base"), st.row_dir("twin")
    study_commands.run_one(st, "twin", again=True)            # run, not copied
    ran = _files(twin)
    assert "same_run_as" not in json.load(open(os.path.join(twin, "summary.json")))
    # the claim behind the key: the two runs wrote the same time series, byte for byte
    assert (gzip.decompress(ran["timeseries.csv.gz"])
            == gzip.decompress(_files(base)["timeseries.csv.gz"]))
    # the plan says the copy; the run copies (a link planted in the done row is not followed)
    os.rename(twin, twin + ".ran")
    os.symlink("/etc/passwd", os.path.join(base, "planted"))
    out = io.StringIO()
    study_commands.plan(st, stream=out)
    line = [ln for ln in out.getvalue().splitlines() if ln.startswith("twin ")][0]
    assert "copy" in line and "the same run as twins/base" in line
    assert "to copy: 1 row(s)" in out.getvalue()
    assert study_commands.run_one(st, "twin") is None
    assert "the same run as twins/base" in capsys.readouterr().err
    copied = _files(twin)
    assert "planted" not in os.listdir(twin)
    assert set(copied) == set(_files(base))
    assert all(copied[n] == _files(base)[n] for n in copied if n != "summary.json")
    s = json.load(open(os.path.join(twin, "summary.json")))
    assert s["same_run_as"] == {"study": "twins", "row": "base", "run_key": key}
    assert study.run_state(twin, st.rows["twin"], st.backend)[0] == "done"
    # and a done row is not run again without --again
    study_commands.run_one(st, "twin")
    assert "is done" in capsys.readouterr().err
    # Slurm: a row that is the same run as a done one is copied, not submitted
    shutil.rmtree(twin)
    out = io.StringIO()
    slurm.submit(st, dry_run=True, stream=out)
    said = out.getvalue()
    assert "row twin is the same run as twins/base (done): it is copied here" in said
    assert "ROWS=(other)" in said          # the one row that must run
