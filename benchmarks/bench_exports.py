"""Benchmark of the researcher side at the paper's scale: export and monitor of a full study.

Puts a study of ``--conditions`` algorithms x ``--participants`` people x (3 demos + 50 videos)
into a fresh database (rows written directly, as the site would have stored them), then times
``collect`` (the read and the statistics), writing every file with the figure, and the monitor
page over HTTP, and prints the figures. SQLite by default; ``--database-url`` for PostgreSQL.

    python benchmarks/bench_exports.py [--participants 30] [--conditions 4] [--database-url URL]
"""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import time
from datetime import timedelta
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fastapi.testclient import TestClient  # noqa: E402
from sqlalchemy import select  # noqa: E402

from app.researcher.exports import collect, write_export  # noqa: E402
from app.security import hash_token, new_public_id, new_token  # noqa: E402
from app.storage.db import Database  # noqa: E402
from app.storage.migrate import upgrade  # noqa: E402
from app.storage.models import Answer, Participant, Stimulus, Trial, utcnow  # noqa: E402
from app.study.definition import load_study_definition  # noqa: E402
from app.study.stimulus_set import load_stimulus_set  # noqa: E402
from app.study.store import StudyContext, sync_study  # noqa: E402
from app.web.main import create_app  # noqa: E402
from tests.app.fakeset import write_fake_stimulus_set  # noqa: E402
from tests.app.researcher_client import sign_in  # noqa: E402
from tests.app.study_env import make_settings, write_study_file  # noqa: E402

ALGORITHMS = ("scripted_pd", "zheng", "naive", "ours", "cotrained", "random")


def fill(db: Database, study: StudyContext, per_condition: int, seed: int) -> int:
    rng = random.Random(seed)
    now = utcnow()
    answers = 0
    with db.write() as session:
        for cid, _ in study.conditions:
            stimuli = session.scalars(select(Stimulus).where(Stimulus.condition_id == cid)
                                      .order_by(Stimulus.role, Stimulus.index)).all()
            for _ in range(per_condition):
                start = now - timedelta(minutes=rng.uniform(30, 600))
                p = Participant(public_id=new_public_id(), study_id=study.id, condition_id=cid,
                                platform="mturk", mode="live", status="completed",
                                session_token_hash=hash_token(new_token()), created_at=start,
                                last_seen_at=start + timedelta(minutes=25), consented_at=start,
                                consent_version="v1", assigned_at=start,
                                comprehension_passed_at=start, trials_finished_at=start,
                                completed_at=start + timedelta(minutes=25),
                                completion_code=new_token(),
                                questionnaire={"differences": "=the leader moved first"})
                session.add(p)
                session.flush()
                for position, s in enumerate(stimuli):
                    t = Trial(token=new_token(), participant_id=p.id, stimulus_id=s.id,
                              position=position, is_demo=s.role == "demo", issued_at=start,
                              issue_count=1, stopped_at=start, stop_video_time=1.0)
                    session.add(t)
                    session.flush()
                    choice = rng.choice(s.labels)
                    left = rng.uniform(0, 5)
                    correct = choice == s.leader_label
                    session.add(Answer(
                        trial_id=t.id, participant_id=p.id, idempotency_key=new_token(),
                        is_demo=t.is_demo, choice_label=choice, leader_label=s.leader_label,
                        correct=correct, confidence=rng.randint(0, 100),
                        score=20 * int(left + 0.999) if correct else 0, received_at=start,
                        server_elapsed_ms=3000.0, reported_time_left=left, time_left_used=left,
                        space_to_click_ms=rng.uniform(300, 2000), replays=0))
                    answers += 1
    return answers


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=30, help="per condition (30)")
    parser.add_argument("--conditions", type=int, default=4, choices=range(1, 7))
    parser.add_argument("--database-url", help="PostgreSQL URL (an empty database); default SQLite")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-exports-"))
    algorithms = ALGORITHMS[:args.conditions]
    write_fake_stimulus_set(tmp / "set", algorithms, demos=3, trials=50)
    url = args.database_url or f"sqlite:///{tmp / 'db.sqlite3'}"
    upgrade(url)
    conditions = "[" + ", ".join(f'"{a}"' for a in algorithms) + "]"
    study_file = write_study_file(tmp / "study.toml", tmp / "set", per_condition=1000, demos=3,
                                  trials=50, conditions=conditions)
    db = Database(url)
    with db.write() as session:
        study = StudyContext.from_row(sync_study(session, load_study_definition(study_file),
                                                 load_stimulus_set(tmp / "set")))
    t0 = time.perf_counter()
    answers = fill(db, study, args.participants, args.seed)
    print(f"database ({db.dialect}): {args.conditions} conditions x {args.participants} participants, "
          f"{answers} answers stored in {time.perf_counter() - t0:.1f} s")
    t0 = time.perf_counter()
    with db.read() as session:
        export = collect(session, study, "bench-secret", utcnow())
    t_cold = time.perf_counter() - t0  # includes importing scipy.stats
    t0 = time.perf_counter()
    with db.read() as session:
        export = collect(session, study, "bench-secret", utcnow())
    t_collect = time.perf_counter() - t0
    t0 = time.perf_counter()
    files = write_export(export, tmp / "out")
    t_write = time.perf_counter() - t0
    size = sum(f.stat().st_size for f in files)
    print(f"collect (read + intervals + tests): {t_collect * 1000:.0f} ms "
          f"(first call, with scipy's import: {t_cold * 1000:.0f} ms)")
    print(f"write {len(files)} files incl. the figure: {t_write * 1000:.0f} ms, {size / 1e6:.2f} MB")
    client = TestClient(create_app(make_settings(tmp, url, study_file), db))
    with client:
        sign_in(client, "test-researcher-token")
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            response = client.get(f"/researcher/studies/{study.slug}")
            times.append(time.perf_counter() - t0)
            assert response.status_code == 200, response.status_code
        t0 = time.perf_counter()
        zipped = client.get(f"/researcher/studies/{study.slug}/export/export.zip")
        t_zip = time.perf_counter() - t0
    times.sort()
    print(f"monitor page: median {times[2] * 1000:.0f} ms, max {times[-1] * 1000:.0f} ms (5 requests)")
    print(f"export.zip download: {t_zip * 1000:.0f} ms, {len(zipped.content) / 1e6:.2f} MB")
    for s in export.summary_for("completed"):
        print(f"  {s.condition:>12}: n={s.participants}, accuracy {100 * s.accuracy.value:.1f}% "
              f"[{100 * s.accuracy.low:.1f}, {100 * s.accuracy.high:.1f}], mean score "
              f"{s.score.value:.1f} [{s.score.low:.1f}, {s.score.high:.1f}]")
    db.dispose()
    return 0


if __name__ == "__main__":
    sys.exit(main())
