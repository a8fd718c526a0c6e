"""Study rows: "done" is decided by content (a hash in summary.json), never by file times.

Git keeps no file times, so a fresh clone is the test: nothing committed may be planned again,
and an edited row must be planned alone. A committed row re-run must reproduce its summary.
"""
import json
import os
import shutil
import subprocess

import pytest

from wetlib.drivers import study

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _planned(clone, target):
    r = subprocess.run(["make", "-n", target, "QUICK=1"], cwd=clone, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return sorted(line.split("wetlib.drivers.study run ")[1].split()[1]
                  for line in r.stdout.splitlines() if "wetlib.drivers.study run " in line)


@pytest.mark.skipif(shutil.which("git") is None or not os.path.isdir(os.path.join(ROOT, ".git")),
                    reason="needs git and a repository")
def test_a_fresh_clone_plans_no_committed_row_and_exactly_an_edited_one(tmp_path):
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", ROOT, str(clone)], check=True, timeout=300)
    # every QUICK compression row is committed and stamped: none is planned
    assert _planned(clone, "study-compression") == []
    # edit one row's parameter: exactly that row is planned (and stale, so it needs asking)
    csv = clone / "studies" / "compression.csv"
    text = csv.read_text().replace("g025,0.025,,,", "g025,0.026,,,")
    assert text != csv.read_text()
    csv.write_text(text)
    assert _planned(clone, "study-compression") == []          # stale rows are kept...
    r = subprocess.run(["make", "-n", "study-compression", "QUICK=1", "RERUN_STALE=1"], cwd=clone,
                       capture_output=True, text=True, timeout=300)
    planned = sorted(line.split("wetlib.drivers.study run ")[1].split()[1]
                     for line in r.stdout.splitlines() if "wetlib.drivers.study run " in line)
    assert planned == ["g025"]                                   # ...and re-run when asked
    assert "g025 is stale" in r.stderr and "liquid.gamma_s 0.025 -> 0.026" in r.stderr


def test_status_names_what_changed(tmp_path, monkeypatch):
    rows = study.read_rows("compression", True)
    row = dict(rows["g025"])
    be = study.DEFAULT_BACKEND
    assert study.row_state("compression", "g025", row, be, True) == ("done", "")
    edited = json.loads(json.dumps(row))
    edited["liquid"]["gamma_s"] = 0.03
    state, why = study.row_state("compression", "g025", edited, be, True)
    assert state == "stale" and "liquid.gamma_s 0.025 -> 0.03" in why
    state, why = study.row_state("compression", "g025", row, "reference", True)
    assert state == "stale" and f"backend {be} -> reference" in why


def test_a_committed_row_re_run_reproduces_its_summary(tmp_path):
    """The reproducibility claim, checkable: QUICK impact g072_v4 on the studies' engine.

    Bit for bit on any CPU where the row records today's portable arithmetic
    (versions.portable_math: tests/test_portable_math.py), else where the floating-point
    platform is the one that made the row (measured: a
    Zen 3 machine without AVX-512 built another packing from the same code and seed; likely
    because numpy and OpenBLAS pick their kernels, and so the order of their sums, by the
    CPU's SIMD set, which the committed rows did not record). On
    another platform: two runs here agree bit for bit, and they agree with the committed row
    within the chaotic spread of single runs (5-15 %, the work-precision study)."""
    from wetlib import scenes
    from wetlib.physics.params import Liquid, Numerics, Params
    from wetlib.run.runner import float_platform, run_scene
    row = study.read_rows("impact", True)["g072_v4"]
    base = os.path.join(study.out_dir("impact", True), "g072_v4")
    committed = json.load(open(os.path.join(base, "summary.json")))
    made_with = json.load(open(os.path.join(base, "params.json")))["versions"]
    made_on = made_with.get("float_platform")
    be = study.DEFAULT_BACKEND
    assert committed["row_hash"] == study.row_hash(row, be)
    params = Params(liquid=Liquid(**row["liquid"]), numerics=Numerics(**row["numerics"]))
    spec = scenes.SCENES[row["scene"]](params, **row["scene_kwargs"])
    new = run_scene(spec, be, str(tmp_path / "again"), progress=False)
    timing = {"wall_s", "particle_steps_per_s", "row_hash", "row_stamp", "restamped",
              "energy_budget_version_why"}
    from wetlib.physics import portable_math
    # the same bits on any CPU where the row was made with today's portable arithmetic
    if made_with.get("portable_math") == portable_math.source_digest() or made_on == float_platform():
        for k, v in committed.items():
            if k not in timing:
                assert new[k] == v, k
        return
    print(f"\nplatform {float_platform()} is not the row's ({made_on}): bitwise check on this "
          f"machine, chaotic-spread check against the row")
    spec = scenes.SCENES[row["scene"]](params, **row["scene_kwargs"])
    twice = run_scene(spec, be, str(tmp_path / "twice"), progress=False)
    for k, v in new.items():
        if k not in timing:
            assert twice[k] == v, k
    for k in ("peak_sigma_zz", "plateau_sigma_zz"):
        assert abs(new[k] / committed[k] - 1) < 0.15, k


def test_no_committed_row_has_a_budget_from_before_its_fix():
    """Every committed summary with an energy budget carries the current accounting's
    version (wetlib.ENERGY_BUDGET_VERSION): the nine dry-runout rows once reported budgets of
    4e-9 to 3.6e-7 that the fixed bed's constant elastic energy had masked."""
    from wetlib.drivers import budget_audit
    from wetlib import ENERGY_BUDGET_VERSION
    old = []
    for d in budget_audit.summaries([os.path.join(ROOT, "results")]):
        s = json.load(open(os.path.join(d, "summary.json")))
        if "final_energy_budget_error" in s and s.get("energy_budget_version") != ENERGY_BUDGET_VERSION:
            old.append(os.path.relpath(d, ROOT))
    assert old == [], f"{len(old)} rows predate the budget's fix: {old}"


def test_a_row_whose_budget_predates_the_fix_is_stale(tmp_path):
    rows = study.read_rows("compression", True)
    row, be = rows["g025"], study.DEFAULT_BACKEND
    src = os.path.join(study.out_dir("compression", True), "g025")
    d = tmp_path / "g025"
    shutil.copytree(src, d)
    assert study.run_state(str(d), row, be) == ("done", "")
    s = json.load(open(d / "summary.json"))
    s.pop("energy_budget_version")
    (d / "summary.json").write_text(json.dumps(s))
    state, why = study.run_state(str(d), row, be)
    assert state == "stale" and "energy budget version 1 -> 2" in why
