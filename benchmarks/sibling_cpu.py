"""What a niced CPU-bound job costs a Python loop, on the same CPU and on the other one.

    python benchmarks/sibling_cpu.py [--repeats 3] [--nice 19]

Pins a pure-Python loop to CPU 0 and times it (best of ``--repeats``) alone, beside a busy loop at
``--nice`` pinned to CPU 0, and beside one pinned to CPU 1. Where the two CPUs are threads of one
physical core (as a VM's vCPUs may be, whatever the guest's topology says), the job on CPU 1 slows
the loop although niceness gives it no share of CPU 0: why the monitor's worker is paused while a
participant's request is served (``app/researcher/worker_gate.py``). Linux only (``taskset``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

LOOP = 5_000_000


def timed_loop(repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        started, total = time.perf_counter(), 0
        for i in range(LOOP):
            total += i
        best = min(best, time.perf_counter() - started)
    return best


def beside(cpu: int | None, nice: int, repeats: int) -> float:
    hog = None
    if cpu is not None:
        hog = subprocess.Popen(["taskset", "-c", str(cpu), "nice", "-n", str(nice), sys.executable,
                                "-c", "while True: pass"])
        time.sleep(0.5)
    try:
        return timed_loop(repeats)
    finally:
        if hog is not None:
            hog.kill()
            hog.wait()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--nice", type=int, default=19)
    args = parser.parse_args()
    if (os.cpu_count() or 1) < 2:
        print("needs two CPUs")
        return 1
    os.sched_setaffinity(0, {0})
    alone = beside(None, args.nice, args.repeats)
    same = beside(0, args.nice, args.repeats)
    other = beside(1, args.nice, args.repeats)
    print(f"{LOOP:,}-step Python loop on CPU 0, best of {args.repeats}; the busy job at nice {args.nice}")
    print(f"  alone                      {alone:.3f} s")
    print(f"  busy job on the same CPU   {same:.3f} s  ({same / alone:.2f}x)")
    print(f"  busy job on the other CPU  {other:.3f} s  ({other / alone:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
