"""How many bytes one monitor view sends: the page, and the participant list it fetches only when
the researcher unfolds it (a study of more than ``INLINE_ROWS`` participants).

    python benchmarks/monitor_page_size.py [--completed 1000]

The bench_monitor study (``leaderid serve`` on SQLite) with ``--completed`` completed participants
written straight into its database; a signed-in researcher gets the monitor page and the list.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_monitor import DEMOS, TRIALS, Researcher  # noqa: E402
from bench_study import SLUG, start_server  # noqa: E402
from monitor_fill import fill_completed  # noqa: E402

from app.storage.db import Database  # noqa: E402
from tests.app.study_env import write_bench_study  # noqa: E402


async def sizes(base: str) -> tuple[int, int, int]:
    researcher = Researcher(base)
    await researcher.sign_in()
    page = await researcher.client.get(f"/researcher/studies/{SLUG}")
    listed = await researcher.client.get(f"/researcher/studies/{SLUG}/participants?fragment=1")
    page.raise_for_status()
    listed.raise_for_status()
    return len(page.content), len(listed.content), listed.text.count("data-participant=")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--completed", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="leaderid-page-size-"))
    study = write_bench_study(folder, SLUG, "Monitor benchmark", DEMOS, TRIALS, 2 * args.completed)
    server = start_server(folder, study, None)
    try:
        db = Database(f"sqlite:///{folder / 'data' / 'leaderid.sqlite3'}")
        fill_completed(db, SLUG, args.completed, args.seed)
        db.dispose()
        page, listed, rows = asyncio.run(sizes(server.base))
    finally:
        server.stop()
    print(f"{args.completed} completed participants: the monitor page {page / 1024:.1f} KiB; the "
          f"participant list, fetched when unfolded, {listed / 1024:.1f} KiB ({rows} rows)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
