"""Make `import yade` work from /usr/bin/python3 (module mode: opens no port).

The Debian package installs YADE's Python package outside sys.path; the `yade`
launcher adds it and also opens a console (0.0.0.0:9000) and an XMLRPC server
(0.0.0.0:21000). Importing the module directly opens neither.
"""
from __future__ import annotations

import os
import sys

YADE_PY_DIR = os.environ.get("WETLIB_YADE_PY", "/usr/lib/x86_64-linux-gnu/yade-double/py")


class YadeMissing(ImportError):
    pass


def import_yade():
    """Return the yade module, or raise YadeMissing with what to do.

    YADE's OpenMP threads: one per process unless OMP_NUM_THREADS says otherwise (set when
    wetlib is imported, see wetlib/__init__.py).
    """
    if YADE_PY_DIR not in sys.path:
        sys.path.insert(0, YADE_PY_DIR)
    try:
        import yade  # noqa: F401
    except ImportError as exc:
        raise YadeMissing(
            f"YADE is not importable ({exc}). Install it with `make setup` (Debian package "
            f"'yade'), or set WETLIB_YADE_PY to the directory holding YADE's 'yade' package "
            f"(looked in {YADE_PY_DIR}).") from exc
    return yade


def yade_available() -> bool:
    try:
        import_yade()
        return True
    except YadeMissing:
        return False


def yade_version() -> str:
    try:
        yade = import_yade()
        from yade import config  # noqa: F401
        return getattr(yade.config, "version", "unknown")
    except Exception:  # version is metadata only
        return "unavailable"
