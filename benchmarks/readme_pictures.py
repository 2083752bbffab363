"""The README's two pictures, made from a fresh start of the study site: a scored trial in progress
(Chromium, through Playwright) and the human-vs-AI figure of the exports.

    python benchmarks/readme_pictures.py [--participants 40] [--out docs/images]

Starts ``leaderid serve`` with the default study on a throw-away data folder (it builds the study's
videos first, a few minutes), takes one participant in headless Chromium through consent, the
instructions check and the practice videos to the first scored video and photographs it a second
into playback; then runs ``--participants`` simulated participants through whole sessions over HTTP
(they answer at random: no people took part, so the "human" side of the figure is chance by design)
and runs ``leaderid export``, whose ``human-vs-ai.png`` (the bundled Scalable-LSTM's accuracy on the
same stimuli beside the participants') is copied next to the screenshot.
"""

from __future__ import annotations

import argparse
import random
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
import uuid
from pathlib import Path

import httpx
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.app.chromium import AUTOPLAY, launch, playwright_api  # noqa: E402
from tests.app.live_server import ServeProcess, serve_environ  # noqa: E402

SLUG = "who-leads"  # the default study (app/studies/default.toml)
CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')
STUDY = tomllib.loads((ROOT / "app" / "studies" / "default.toml").read_text())
# The instructions check answered right, as a participant who read them would.
CHECK = {f"q_{q['key']}": str(q["answer"]) for q in STUDY.get("comprehension", [])}


def screenshot_trial(base: str, path: Path) -> None:
    """One participant from the direct link to the first scored video, photographed while it plays."""
    with playwright_api().sync_playwright() as pw:
        browser = launch(pw, AUTOPLAY)
        page = browser.new_context(viewport={"width": 1100, "height": 860}).new_page()
        page.set_default_timeout(60_000)
        page.goto(f"{base}/study/{SLUG}")
        page.click("#start")
        page.click("#agree")
        page.wait_for_selector("#check")
        for name, value in CHECK.items():
            page.check(f"input[name={name}][value='{value}']")
        page.click("#check-submit")
        page.wait_for_selector("#task")
        while True:  # the practice videos: stop, choose, submit, next
            page.wait_for_function("() => /^(Practice|Video) /.test(document.getElementById('trial-label').textContent)")
            if page.locator("#trial-label").inner_text().startswith("Video"):
                break
            page.wait_for_selector("#stop:not([disabled])")
            page.click("#stop")
            page.click("#choices button[data-label='1']")
            page.click("#submit")
            page.wait_for_selector("#feedback:not(.hidden)")
            page.click("#next")
        page.wait_for_selector("#stop:not([disabled])")
        page.wait_for_function("() => document.getElementById('video').currentTime > 1.0")
        page.screenshot(path=str(path))
        browser.close()


def simulated_participant(base: str, rng: random.Random) -> bool:
    """A whole session over HTTP with random answers; True when it reached the completion code."""
    study = f"{base}/study/{SLUG}"
    with httpx.Client(timeout=60, follow_redirects=True) as client:
        csrf = ""

        def page(path: str) -> str:
            nonlocal csrf
            text = client.get(study + path).text
            found = CSRF.search(text)
            csrf = found.group(1) if found else csrf
            return text

        def form(path: str, data: dict[str, str]) -> None:
            client.post(study + path, data={"csrf_token": csrf, **data}).raise_for_status()

        welcome = page("")  # the direct link's welcome page: its Start form opens the session
        start = re.search(r'name="start_token" value="([^"]+)"', welcome).group(1)
        client.post(f"{study}/start", data={"start_token": start}).raise_for_status()
        page("/consent")
        form("/consent", {"consent_version": str(STUDY["consent"]["version"]), "decision": "agree"})
        page("/instructions")
        form("/instructions", CHECK)
        page("/task")
        while (trial := client.get(f"{study}/api/trial").raise_for_status().json()["trial"]) is not None:
            video_time = round(rng.uniform(0.5, 4.5), 3)
            headers = {"X-CSRF-Token": csrf}
            client.post(f"{study}/api/trials/{trial['token']}/stop", json={"video_time": video_time, "client_ms": 1000.0},
                        headers=headers).raise_for_status()
            client.post(f"{study}/api/trials/{trial['token']}/answer", headers=headers, json={
                "idempotency_key": uuid.uuid4().hex, "choice": rng.choice(trial["labels"]),
                "confidence": rng.randint(0, 100), "video_time": video_time, "space_ms": 1000.0,
                "click_ms": 1500.0, "submit_ms": 2000.0}).raise_for_status()
        page("/questionnaire")
        form("/questionnaire", {f"a_{q['key']}": "simulated participant (random answers)"
                                for q in STUDY.get("questionnaire", [])})
        return 'id="completion-code"' in page("/done")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--participants", type=int, default=40, help="simulated participants (random answers)")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    parser.add_argument("--seed", type=int, default=0, help="the simulated participants' random answers")
    parser.add_argument("--work", type=Path, default=None,
                        help="a folder for the site's data kept after the run (default: a temporary one); a "
                             "second run on it reuses the videos and starts a new database")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="leaderid-pictures-") as tmp:
        folder = Path(tmp) if args.work is None else args.work
        folder.mkdir(parents=True, exist_ok=True)
        for old in (folder / "data").glob("leaderid.sqlite3*"):  # no participant of an earlier run
            old.unlink()
        env = serve_environ(folder / "data", LEADERID_ENV="development", LEADERID_ENTRY_RATE_LIMIT="0")
        server = ServeProcess(folder, [], env)
        print("starting leaderid serve (the first start builds the default study's videos) ...", flush=True)
        server.start(timeout_s=1800)
        try:
            screenshot_trial(server.base, args.out / "trial.png")
            print(f"wrote {args.out / 'trial.png'}", flush=True)
            rng = random.Random(args.seed)
            done = sum(simulated_participant(server.base, rng)
                       for _ in tqdm(range(args.participants), desc="simulated participants", unit="participant"))
            print(f"{done} of {args.participants} simulated participants finished", flush=True)
        finally:
            server.stop()
        export = folder / "export"
        subprocess.run([sys.executable, "-m", "app.cli", "export", "--study", SLUG, "--out", str(export)],
                       cwd=folder, env=env, check=True)
        shutil.copy(export / "human-vs-ai.png", args.out / "human-vs-ai.png")
        print(f"wrote {args.out / 'human-vs-ai.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
