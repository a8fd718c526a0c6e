"""A single-node Slurm on this machine, to try the Slurm commands without a cluster: munge,
slurmctld and slurmd on loopback, with a slurm.conf written for localhost into a directory.

Used by tests/test_slurm.py (a pytest fixture) and runnable by hand:
    sudo /usr/bin/python3 -m wetlib.drivers.slurm_local DIR   # starts it; prints `export SLURM_CONF=...`
Needs root (munged runs as the munge user, slurmd as root). The packages are installed on
demand (Debian's slurm-wlm and munge).
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time

PACKAGES = ("slurm-wlm", "munge")


def install():
    """Debian's slurm-wlm and munge, where missing (root: apt-get). Returns why not, or None."""
    if all(shutil.which(b) for b in ("sbatch", "slurmctld", "slurmd", "munged")):
        return None
    if os.geteuid() != 0:
        return "slurm-wlm and munge are not installed, and installing them needs root"
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    r = subprocess.run(["apt-get", "install", "-y", "-qq", "--no-install-recommends", *PACKAGES],
                       env=env, capture_output=True, text=True)
    if r.returncode != 0:
        subprocess.run(["apt-get", "update", "-qq"], env=env, capture_output=True)
        r = subprocess.run(["apt-get", "install", "-y", "-qq", "--no-install-recommends", *PACKAGES],
                           env=env, capture_output=True, text=True)
    return None if r.returncode == 0 else f"apt-get install {' '.join(PACKAGES)} failed: {r.stderr[-300:]}"


CONF = """ClusterName=wetdem-test
SlurmctldHost={host}(127.0.0.1)
SlurmctldPort={ctld_port}
SlurmdPort={d_port}
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
SchedulerType=sched/backfill
SlurmUser=root
SlurmdUser=root
StateSaveLocation={d}/state
SlurmdSpoolDir={d}/spool
SlurmctldPidFile={d}/slurmctld.pid
SlurmdPidFile={d}/slurmd.pid
SlurmctldLogFile={d}/slurmctld.log
SlurmdLogFile={d}/slurmd.log
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={mem} State=UNKNOWN
PartitionName=test Nodes={host} Default=YES MaxTime=INFINITE State=UP
"""


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalSlurm:
    def __init__(self, d):
        self.dir = os.path.abspath(d)
        self.conf = os.path.join(self.dir, "slurm.conf")
        self.procs = []

    def start(self, timeout=60):
        os.makedirs(os.path.join(self.dir, "state"), exist_ok=True)
        os.makedirs(os.path.join(self.dir, "spool"), exist_ok=True)
        host = socket.gethostname()
        mem = int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20 * 0.8)
        with open(self.conf, "w") as f:
            f.write(CONF.format(host=host, d=self.dir, cpus=os.cpu_count(), mem=mem,
                                ctld_port=_free_port(), d_port=_free_port()))
        self.env = dict(os.environ, SLURM_CONF=self.conf)
        self._munge()
        for daemon in ("slurmctld", "slurmd"):
            self.procs.append(subprocess.Popen([daemon, "-D", "-f", self.conf], env=self.env,
                                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        t0 = time.time()
        while time.time() - t0 < timeout:
            r = subprocess.run(["sinfo", "-h", "-o", "%T"], env=self.env, capture_output=True, text=True)
            if r.returncode == 0 and r.stdout.strip() in ("idle", "mixed", "allocated"):
                return self
            time.sleep(0.5)
        self.stop()
        raise RuntimeError(f"local Slurm did not come up in {timeout} s (logs in {self.dir})")

    def _munge(self):
        if subprocess.run(["munge", "-n"], capture_output=True).returncode == 0:
            return        # a munged already answers
        key = "/etc/munge/munge.key"
        if not os.path.exists(key):
            with open(key, "wb") as f:
                f.write(os.urandom(128))
            shutil.chown(key, "munge", "munge")
            os.chmod(key, 0o400)
        for d in ("/run/munge", "/var/lib/munge", "/var/log/munge"):
            os.makedirs(d, exist_ok=True)
            shutil.chown(d, "munge", "munge")
        subprocess.run(["runuser", "-u", "munge", "--", "munged"], check=True)

    def stop(self):
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
        self.procs = []


if __name__ == "__main__":
    why = install()
    if why:
        sys.exit(why)
    s = LocalSlurm(sys.argv[1] if len(sys.argv) > 1 else "/tmp/wetdem-slurm").start()
    print(f"export SLURM_CONF={s.conf}   # daemons: {[p.pid for p in s.procs]}")
    try:
        signal.pause()          # until Ctrl-C
    except KeyboardInterrupt:
        s.stop()
