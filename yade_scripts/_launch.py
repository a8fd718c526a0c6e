"""Shared entry for the yade_scripts: run one scene on the YADE backend, exit non-zero on failure."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def launch(scene):
    from wetlib.cli import main
    args = [a for a in sys.argv[1:] if a != "--"]
    try:
        code = main(["run", scene, "--backend", "yade"] + args)
    except SystemExit as exc:        # argparse --help / usage errors
        code = exc.code if isinstance(exc.code, int) else 1
    except Exception as exc:         # noqa: BLE001 - report, then fail the batch job
        print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    # yade's launcher ignores sys.exit codes in some paths: leave through os._exit
    os._exit(code)
