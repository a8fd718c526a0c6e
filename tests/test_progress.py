"""Long computations report their progress: steps, simulated time, rate and time left."""
import io

from wetlib.run.progress import Progress


def test_progress_line_has_steps_time_rate_and_time_left():
    out = io.StringIO()
    p = Progress(1000, "column: wet settling 1/2", stream=out)
    p.update(250, 2.5e-5, force=True, note=" (at most)")
    line = out.getvalue()
    assert line.startswith("[column: wet settling 1/2] step 250/1000  t = 2.5000e-05 s")
    assert "steps/s" in line and line.rstrip().endswith("s left (at most)")
    # between reports it stays quiet (every 5 s by default)
    p.update(300, 3e-5)
    assert out.getvalue() == line
