"""Shared entry for the yade_scripts: the scene runs in module mode, with no network server.

YADE's launcher (`yade -n -x script.py`) opens a Python console on 0.0.0.0:9000 and an
unauthenticated XMLRPC server on 0.0.0.0:21000 before it runs the script. This entry
replaces the launcher's process at once (exec) by `/usr/bin/python3 -m wetlib run SCENE
--backend yade ...`, which imports YADE as a module and opens no port. Python's sockets are
not inherited across exec (PEP 446), so both servers close with the launcher's image; they
are open only for the second or so that the launcher takes to reach this script.
"""
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PY = "/usr/bin/python3"


def launch(scene):
    args = [a for a in sys.argv[1:] if a != "--"]
    sys.stdout.flush()
    sys.stderr.flush()
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    os.chdir(os.environ.get("PWD", os.getcwd()))
    os.execve(PY, [PY, "-m", "wetlib", "run", scene, "--backend", "yade"] + args, env)
