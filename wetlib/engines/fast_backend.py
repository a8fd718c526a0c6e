"""The compiled engine behind the backend contract: the reference backend, stepped by
fast.FastEngine (same set-up, frames and measures; compiled steps)."""
from __future__ import annotations

from .fast import FastEngine
from .reference_backend import ReferenceBackend


class FastBackend(ReferenceBackend):
    name = "fast"
    engine_cls = FastEngine
