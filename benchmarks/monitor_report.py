"""The figures of benchmarks/bench_monitor.py as a table, and docs/benchmarks.md made from its
results file (the page is generated: edit this, never the page)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["RESULTS", "render_docs", "table"]

ROOT = Path(__file__).resolve().parents[1]
RESULTS = "benchmarks/results/monitor/results.json"
PAGE = ROOT / "docs" / "benchmarks.md"

# (label, key, unit, target, passes) per row of the table.
ROWS = [
    ("answer p50 alone", "answer_p50_alone_ms", "ms", "", None),
    ("answer p99 alone", "answer_p99_alone_ms", "ms", "", None),
    ("answer p50 with the researcher", "answer_p50_watched_ms", "ms", "", None),
    ("answer p99 with the researcher", "answer_p99_watched_ms", "ms", "", None),
    ("p99 with / without", "p99_ratio", "x", "<= 1.2", lambda v: v <= 1.2),
    ("monitor page p50", "monitor_p50_ms", "ms", "", None),
    ("monitor page p95", "monitor_p95_ms", "ms", "<= 300", lambda v: v <= 300),
    ("monitor page, first view (waits for the first snapshot)", "monitor_first_view_ms", "ms", "",
     None),
    ("snapshot build (worker process: read, statistics, every file)", "snapshot_build_s", "s", "",
     None),
    ("export.zip download, slowest", "zip_max_s", "s", "<= 10", lambda v: v <= 10),
    ("export.zip size", "zip_mb", "MB", "", None),
    ("server process peak memory growth", "server_rss_growth_mb", "MB", "<= 200",
     lambda v: v <= 200),
    ("server + monitor worker peak memory growth", "server_and_worker_rss_growth_mb", "MB", "",
     None),
    ("large study: monitor page p95", "large_monitor_p95_ms", "ms", "<= 1000", lambda v: v <= 1000),
    ("large study: snapshot build (worker)", "large_snapshot_build_s", "s", "", None),
    ("errors", "errors", "", "0", lambda v: v == 0),
]


def _cell(value: object) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:,.2f}" if abs(value) < 10 else f"{value:,.0f}"
    return f"{value:,}" if isinstance(value, int) else str(value)


def _rows(run: dict) -> list[list[str]]:
    results = run["results"]
    out = []
    for label, key, unit, target, passes in ROWS:
        cells = []
        for r in results:
            value = r.get(key)
            mark = ""
            if passes is not None and isinstance(value, int | float):
                mark = " ✓" if passes(value) else " ✗"
            cells.append(_cell(value) + mark)
        out.append([label + (f" ({unit})" if unit else ""), *cells, target])
    return out


def table(run: dict) -> str:
    """The figures as a plain-text table (one column per database)."""
    head = ["", *(r["backend"] for r in run["results"]), "target"]
    rows = [head, *_rows(run)]
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True))
                     for row in rows)


def _markdown_table(run: dict) -> list[str]:
    head = ["Figure", *(r["backend"] for r in run["results"]), "Target"]
    return ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|",
            *("| " + " | ".join(row) + " |" for row in _rows(run))]


def _other_runs() -> list[str]:
    """A section for every other results file beside RESULTS (thread.json, a rerun)."""
    import json

    lines: list[str] = []
    for path in sorted((ROOT / RESULTS).parent.glob("*.json")):
        if path.name == Path(RESULTS).name:
            continue
        run = json.loads(path.read_text())
        thread = run.get("worker") == "thread"
        lines += [
            "## For comparison: the snapshots built on a thread of the server" if thread
            else f"## Another run: {path.name}",
            "",
            f"`{run['command']}` ({run['finished']}, load: {run['load'] or 'not stated'}; "
            f"results: `{path.relative_to(ROOT)}`).",
            "",
            *([run["note"], ""] if run.get("note") else []),
        ]
        if any(r.get("placebo") for r in run["results"]):
            lines += ["An A/A run (`--placebo`): the windows alternate as above, but nobody watches "
                      "in either, so its \"ratio\" is what this machine's own noise gives.", ""]
        if run.get("give_way") is False:
            lines += ["The same measurement with `LEADERID_MONITOR_GIVE_WAY=false`: the worker, "
                      "though niced, is not paused while the participants' requests are served.", ""]
        if thread:
            lines += ["The same measurement with `LEADERID_MONITOR_WORKER=thread`: the statistics on "
                      "a thread of the server process that answers the participants. They are pure "
                      "Python and numpy under the GIL, so the answers wait for them in slices; this "
                      "is why the site builds them in a process of its own.", ""]
        lines += [*_markdown_table(run), ""]
    return lines


def _design(r: dict) -> str:
    """How the alone and watched answers were taken, in words."""
    if r.get("alternate_s"):
        return (f"one cohort over {2 * r['phase_s']:g} s in {r['windows']} alternate windows of "
                f"{r['alternate_s']:g} s, alone first, then watched, and so on (so that a change in "
                f"the machine's speed falls on both sides alike; the first {r['settle_s']:g} s of each "
                "alone window are left out, while a snapshot started by the last view may still be "
                "built)")
    return f"over two phases of {r['phase_s']:g} s, each with its own participants: alone, then watched"


def render_docs(run: dict) -> Path:
    """Write docs/benchmarks.md from ``run`` (the results file's contents) and, if it is there,
    the thread comparison's file; returns the page's path."""
    first = run["results"][0]
    lines = [
        "# Benchmarks",
        "",
        "<!-- Generated by benchmarks/bench_monitor.py from "
        f"{RESULTS}; do not edit by hand. -->",
        "",
        "## The researcher's monitor beside a live study",
        "",
        f"`{run['command']}` ({run['finished']}): {first['completed']:,} completed participants in "
        f"the database (3 demos + 50 videos each) and {first['live']} participants taking the study "
        f"at once, {first['think_s']:g} s per trial, {_design(first)}: a signed-in researcher "
        "reloads the monitor every "
        f"{first.get('monitor_every_s', 3):g} s and downloads `export.zip` every "
        f"{first.get('zip_every_s', 60):g} s. Answer latencies count from the end of the participants' "
        "arrival. Then completed participants are added up to "
        f"{first.get('large_completed', 0):,} and the monitor is timed again. One server process "
        "(`leaderid serve`) per database.",
        "",
        f"Machine: {run['cpus']} CPU cores; what else ran: {run['load'] or 'not stated'} "
        f"(load average at the end of each run: "
        f"{', '.join(str(r['load_average']) for r in run['results'])}); niceness of the benchmark "
        f"and its server {run['nice']}. ✓ / ✗: the target met / missed in this run. The speed of "
        "this shared virtual machine drifts from run to run (and within one: the alternate windows "
        "put both sides under the same drift): compare the two sides of one run, and the runs below.",
        "",
        *_markdown_table(run),
        "",
        "How the monitor gets there: every view is served from the study's last snapshot, which a "
        "worker process builds (the whole export, its tests and figure and every download file) "
        "at most one at a time; a view of a snapshot older than `LEADERID_MONITOR_REFRESH_S` "
        "(and than its build time over `LEADERID_MONITOR_DUTY`) starts the next one in the "
        "background, and downloads stream the snapshot's files "
        "(`app/researcher/monitor_cache.py`). A view reads nothing from the database, and a study "
        "of more than 20 participants sends its participant list only when it is unfolded. The "
        "worker is niced and, since niceness cannot keep it off the answers where two vCPUs share "
        "a physical core, it is paused while a participant's request is served "
        "(`app/researcher/worker_gate.py`, `LEADERID_MONITOR_GIVE_WAY`). On this machine a nice-19 "
        "CPU job on the other vCPU made a Python loop take 1.8 times as long at one time of the "
        "day and 1.0 times at another (`python benchmarks/sibling_cpu.py`, "
        "`benchmarks/results/monitor/sibling_cpu.txt`): the host's placement of the vCPUs "
        "changes, and with it the speed of every run on this page.",
        "",
        *_other_runs(),
        "Other benchmarks (training, rendering, the study site alone): "
        "[Results: benchmarks](results/benchmarks.md).",
        "",
    ]
    PAGE.write_text("\n".join(lines), encoding="utf-8")
    return PAGE
