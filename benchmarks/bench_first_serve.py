"""The first `leaderid serve` on a fresh clone: seconds until the links are printed and the
participant page of the default study answers.

    python benchmarks/bench_first_serve.py [--repo .] [--port 8765]

Clones the repository (its committed tree) into a temporary folder, starts `python -m app.cli serve`
there with an empty data folder (so the default study's videos are built, as on a new machine),
and polls until the printed participant link answers 200. Prints the load average at the start:
take the figure on a quiet machine.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repo", default=str(Path(__file__).resolve().parent.parent))
    ap.add_argument("--port", type=int, default=8765)
    ap.add_argument("--timeout", type=float, default=900.0, help="give up after this many seconds")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        clone = Path(tmp) / "leaderid"
        subprocess.run(["git", "clone", "-q", args.repo, str(clone)], check=True)
        load = os.getloadavg()[0]
        env = {**os.environ, "LEADERID_DATA_DIR": str(Path(tmp) / "data"), "PYTHONUNBUFFERED": "1"}
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(args.port)], cwd=clone, env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        lines: list[str] = []
        threading.Thread(target=lambda: [lines.append(x) for x in proc.stdout], daemon=True).start()
        link = links_at = None
        try:
            while time.perf_counter() - t0 < args.timeout:
                if proc.poll() is not None:
                    print("".join(lines[-30:]))
                    raise SystemExit(f"serve exited with {proc.returncode} before answering")
                if link is None:
                    found = [m.group(0) for x in lines for m in re.finditer(rf"http://127\.0\.0\.1:{args.port}/\S*", x)]
                    participant = [u for u in found if "/study/" in u or "/start" in u or "/s/" in u]
                    if participant or found:
                        link, links_at = (participant or found)[0], time.perf_counter() - t0
                if link is not None:
                    try:
                        with urllib.request.urlopen(link, timeout=5) as resp:
                            if resp.status == 200:
                                answered = time.perf_counter() - t0
                                break
                    except OSError:
                        pass
                time.sleep(0.25)
            else:
                raise SystemExit(f"no answer within {args.timeout:.0f} s")
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    built = next((x.strip() for x in reversed(lines) if "episode" in x.lower() and "it/s" not in x), "")
    print(f"load average at the start: {load:.2f} (take the figure on a quiet machine)")
    print(f"links printed after {links_at:.1f} s; {link} answered 200 after {answered:.1f} s")
    if built:
        print(f"last build line: {built[:200]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
