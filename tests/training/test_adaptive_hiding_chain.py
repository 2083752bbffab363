"""benchmarks/adaptive_hiding.py resumes a chain where it stopped and hands each segment the last one's λ_μ."""

import argparse
import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _script():
    spec = importlib.util.spec_from_file_location("adaptive_hiding", ROOT / "benchmarks" / "adaptive_hiding.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _finish(folder: Path, lam: float | None, success: float) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "checkpoint.pt").write_bytes(b"")
    ev = {f"n{n}_{gs}": {"success_rate": success} for n in (6, 12) for gs in ("region", "top")}
    (folder / "metrics.json").write_text(json.dumps({"eval": ev}))
    if lam is not None:
        (folder / "hiding.json").write_text(json.dumps({"lambda_final": lam}))
    (folder / "adversary_eval.json").write_text(json.dumps({"region": 0.1, "top": 0.2}))


def test_a_chain_skips_what_finished_restarts_what_did_not_and_carries_lambda(tmp_path, monkeypatch):
    mod = _script()
    out = tmp_path / "runs"
    _finish(out / "seed0" / "imitate", None, 0.0)
    _finish(out / "seed0" / "segment1", 3.25, 0.5)
    partial = out / "seed0" / "segment2"
    (partial / "tb").mkdir(parents=True)
    (partial / "tb" / "events").write_text("half a run")
    calls = []

    def fake_run(cmd, log):
        assert not partial.exists() or cmd[cmd.index("--out") + 1] != str(partial)  # cleared before it starts again
        calls.append(cmd)
        seg = Path(cmd[cmd.index("--out") + 1])
        _finish(seg, float(cmd[cmd.index("--lambda-mu") + 1]) * 2, 0.9)

    monkeypatch.setattr(mod, "run", fake_run)
    monkeypatch.setattr(mod, "adversary_accuracy", lambda args, controller, cache, seed: json.loads(cache.read_text())
                        if cache.is_file() else {"region": 0.99, "top": 1.0})
    assert mod.main(["--seeds", "0", "--segments", "3", "--out", str(out)]) == 0
    assert [c[c.index("--out") + 1] for c in calls] == [str(out / "seed0" / "segment2"), str(out / "seed0" / "segment3")]
    assert calls[0][calls[0].index("--init") + 1] == str(out / "seed0" / "segment1" / "checkpoint.pt")
    assert calls[0][calls[0].index("--lambda-mu") + 1] == "3.25"  # segment 1's last λ_μ
    assert calls[1][calls[1].index("--lambda-mu") + 1] == "6.5"  # segment 2's
    assert not (out / "seed0" / "segment2" / "tb").exists()  # the unfinished run's files are gone
    rows = mod.table(argparse.Namespace(out=out, segments=3, frames=2_000_000, adversary="x", threads=1, observe=False), [0])
    assert [k for k in rows] == ["ours seed 0, 2M", "ours seed 0, 4M", "ours seed 0, 6M", "bundled Naive MARL"]
    assert rows["ours seed 0, 2M"]["success_n6_top"] == 0.5 and rows["ours seed 0, 6M"]["lambda_final"] == 13.0
    calls.clear()
    assert mod.main(["--seeds", "0", "--segments", "3", "--out", str(out), "--write", str(tmp_path / "w")]) == 0
    assert calls == []  # everything finished: only the table
    written = json.loads((tmp_path / "w" / "table.json").read_text())
    assert written["rows"]["ours seed 0, 4M"]["success_n12_region"] == 0.9 and "commit" in json.dumps(written["provenance"])
    assert (tmp_path / "w" / "adaptive_hiding.png").stat().st_size > 0
