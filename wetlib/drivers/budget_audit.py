"""The energy budget's audit over committed rows: which summaries carry a budget computed
before the accounting's last fix (wetlib.ENERGY_BUDGET_VERSION), stamping those the fix
provably did not change.

    python3 -m wetlib.drivers.budget_audit [ROOT ...]      # default: results/

The fix of version 2 (efe011a) dropped the pairs of a fixed grain with a wall. It changed the
budget only in scenes that have fixed grains (the column's bed), and only for rows run before
it. A summary without a version stamp is therefore
- stamped version 2 when its scene has no fixed grains (compression, impact): the same
  budget before and after the fix;
- stamped version 2 when its run's commit descends from the fix (git merge-base);
- left unstamped otherwise, and listed: such a row is stale (study.run_state) and must run
  again.
Every stamp records why (`energy_budget_version_why`). Nothing else in the summary changes.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

FIX_COMMIT = "efe011a"             # "Pairs: a fixed grain against a wall is no pair"
SCENES_WITHOUT_FIXED_GRAINS = ("compression", "impact")


def _descends_from_fix(commit):
    """Whether `commit` (a params.json git_commit, perhaps '+dirty') has the fix in its
    history; None where git cannot tell (no commit recorded, or not in this clone)."""
    if not commit:
        return None
    r = subprocess.run(["git", "merge-base", "--is-ancestor", FIX_COMMIT, commit.split("+")[0]],
                       capture_output=True)
    return {0: True, 1: False}.get(r.returncode)


def why_current(summary, params):
    """Why this summary's budget is that of the current accounting ('' where it may not be)."""
    if summary.get("scene") in SCENES_WITHOUT_FIXED_GRAINS:
        return f"scene {summary['scene']} has no fixed grains: {FIX_COMMIT} changed nothing in it"
    commit = params.get("git_commit")
    if _descends_from_fix(commit):
        return f"run at {commit[:12]}, which descends from {FIX_COMMIT}"
    return ""


def summaries(roots):
    for root in roots:
        for d, _, files in sorted(os.walk(root)):
            if "summary.json" in files and "params.json" in files:
                yield d


def audit(roots, stream=sys.stdout):
    """Stamp what is provably current; return the run directories that must run again."""
    from .. import ENERGY_BUDGET_VERSION
    from ..run.rundir import write_json
    stale, stamped = [], 0
    for d in summaries(roots):
        with open(os.path.join(d, "summary.json")) as f:
            s = json.load(f)
        if "final_energy_budget_error" not in s or "energy_budget_version" in s:
            continue
        with open(os.path.join(d, "params.json")) as f:
            why = why_current(s, json.load(f))
        if why and ENERGY_BUDGET_VERSION == 2:
            write_json(os.path.join(d, "summary.json"),
                       dict(s, energy_budget_version=2, energy_budget_version_why=why))
            stamped += 1
        else:
            stale.append(d)
    print(f"budget audit: {stamped} summaries stamped; {len(stale)} predate the fix and must "
          "run again" + "".join(f"\n  {d}" for d in stale), file=stream)
    return stale


if __name__ == "__main__":
    audit(sys.argv[1:] or ["results"])
