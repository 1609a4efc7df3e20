"""CPU seconds of a command's whole process tree, the processes it does not wait for included.

    python benchmarks/tree_cpu.py -- python -m pytest -q -p no:xdist tests/test_ray.py

``/usr/bin/time`` counts a command and the children it waited for; a Ray test's workers are
children of Ray's raylet, killed at shutdown, so their compiles are not counted there. This
runs the command, reads ``/proc`` every ``--every`` seconds and adds up each descendant's
last-seen user + system time (a process that ends between two samples loses at most that
interval), then prints the total, the wall time and the command's exit status (Linux only).
"""

import argparse
import os
import subprocess
import sys
import time

TICK = os.sysconf("SC_CLK_TCK")


def _processes() -> dict:
    """``{pid: (ppid, cpu seconds)}`` of every process readable in ``/proc``."""
    out = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        out[int(name)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / TICK)
    return out


def tree_cpu(argv: list, every: float = 2.0) -> tuple[float, float, int]:
    """Run ``argv``; return (CPU seconds of its process tree, wall seconds, exit status)."""
    start = time.monotonic()
    proc = subprocess.Popen(argv)
    seen = {}
    while True:
        procs = _processes()
        for pid, (_, cpu) in procs.items():
            p = pid
            while p in procs and p != proc.pid:
                p = procs[p][0]
            if p == proc.pid:
                seen[pid] = max(seen.get(pid, 0.0), cpu)
        if proc.poll() is not None:
            break
        time.sleep(every)
    return sum(seen.values()), time.monotonic() - start, proc.returncode


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--every", type=float, default=2.0, help="seconds between samples")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="the command, after --")
    args = parser.parse_args()
    argv = args.command[1:] if args.command[:1] == ["--"] else args.command
    cpu, wall, status = tree_cpu(argv, args.every)
    print(f"{cpu:.1f} s CPU (process tree), {wall:.1f} s wall, exit status {status}", file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
