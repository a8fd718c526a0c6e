"""Progress of a long computation on stderr: steps, simulated time, rate and time left."""
from __future__ import annotations

import math
import sys
import time


class Progress:
    """Steps, simulated time, rate and time left on stderr, every few seconds."""

    def __init__(self, total_steps, label, every_s=5.0, stream=sys.stderr, start_step=0):
        self.total, self.label, self.every, self.stream = total_steps, label, every_s, stream
        self.start = start_step         # a resumed run: the rate counts this session's steps
        self.t0 = self.last = time.perf_counter()

    def update(self, step, sim_time, force=False, note=""):
        now = time.perf_counter()
        if not force and now - self.last < self.every:
            return
        self.last = now
        rate = (step - self.start) / max(now - self.t0, 1e-9)
        left = (self.total - step) / rate if rate > 0 else math.inf
        print(f"[{self.label}] step {step}/{self.total}  t = {sim_time:.4e} s  "
              f"{rate:.0f} steps/s  ~{left:.0f} s left{note}", file=self.stream, flush=True)
