"""YADE batch script: `yade -n -x yade_scripts/impact.py --out DIR [options]` (options: --help).

The same scene, options and outputs as `python3 -m wetlib run impact --backend yade`.
Note: the yade launcher opens a console (0.0.0.0:9000) and an XMLRPC server
(0.0.0.0:21000); the Makefile, studies and tests use module mode, which opens none.
"""
import os
import sys

# yade runs the script with __file__ = /usr/bin/yade; sys.argv[0] is the script
sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))
from _launch import launch  # noqa: E402

launch("impact")
