"""REPORT.html and the ``.html`` animation in a real browser (headless Chromium).

A small page opens the file under test in an iframe, waits, and writes what it finds into
its own DOM, which ``chromium --dump-dom`` prints: every image's ``naturalWidth`` (0 means
the browser could not decode it) and, for the animation, the frame shown and the slider
position before and after pressing its play button.  A screenshot of each page is saved
(``QUADWIND_SCREENSHOTS`` names a folder to keep them; default: the test's tmp folder).

Debian's ``chromium`` package gives ``/usr/bin/chromium``; ``.ci/run`` installs it.  Where
no Chromium is installed the tests skip, saying so.
"""

from __future__ import annotations

import html
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from quadwind.cli import main

CHROMIUM = next(
    (p for p in (shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome")) if p),
    None,
)
pytestmark = [
    pytest.mark.skipif(CHROMIUM is None, reason="no Chromium (apt-get install chromium)"),
    pytest.mark.xdist_group("reproduction"),  # with the session's quick reproduction
]
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--allow-file-access-from-files"]

PROBE = """<!doctype html><html><body><pre id="result">pending</pre>
<iframe id="f" src="{src}" width="1200" height="900"></iframe>
<script>
const f = document.getElementById('f');
f.onload = () => setTimeout(() => {{
  const d = f.contentDocument;
  const out = {{imgs: Array.from(d.images).map(i => [i.id, i.complete, i.naturalWidth])}};
  const img = d.querySelector('img[id^="_anim_img"]');
  if (img) {{
    const slider = d.querySelector('input[type="range"]');
    out.before = [img.src.length, img.src.slice(-64), slider ? +slider.value : -1];
    const play = Array.from(d.querySelectorAll('button'))
      .find(b => (b.getAttribute('onclick') || '').includes('play_animation'));
    play.click();
    setTimeout(() => {{
      out.after = [img.src.length, img.src.slice(-64), slider ? +slider.value : -1];
      document.getElementById('result').textContent = JSON.stringify(out);
    }}, 1500);
  }} else {{
    document.getElementById('result').textContent = JSON.stringify(out);
  }}
}}, 1000);
</script></body></html>
"""


def probe(page: Path, work: Path) -> dict:
    """Open ``page`` in Chromium through the probe page; return what the probe found."""
    work.mkdir(parents=True, exist_ok=True)
    check = work / f"probe-{page.stem}.html"
    check.write_text(PROBE.format(src=page.resolve().as_uri()))
    p = subprocess.run(
        [CHROMIUM, *FLAGS, "--virtual-time-budget=15000", "--dump-dom", check.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    )
    m = re.search(r'<pre id="result">(.*?)</pre>', p.stdout, flags=re.S)
    assert m, f"the probe page did not load: {p.stderr[-1500:]}"
    assert m.group(1) != "pending", "the page under test did not finish loading"
    return json.loads(html.unescape(m.group(1)))


def screenshot(page: Path, tmp_path: Path) -> Path:
    keep = Path(os.environ.get("QUADWIND_SCREENSHOTS", tmp_path))
    keep.mkdir(parents=True, exist_ok=True)
    shot = keep / f"{page.stem}.png"
    subprocess.run(
        [CHROMIUM, *FLAGS, "--window-size=1280,2400", f"--screenshot={shot}", page.as_uri()],
        capture_output=True,
        timeout=120,
    )
    assert shot.is_file() and shot.stat().st_size > 20_000, "no screenshot"
    return shot


def test_report_html_images_all_decode(quick_reproduction, tmp_path):
    page = quick_reproduction / "REPORT.html"
    found = probe(page, tmp_path)
    n_figs = len(re.findall(r"<img ", page.read_text()))
    assert len(found["imgs"]) == n_figs >= 8
    bad = [i for i, (_, done, w) in enumerate(found["imgs"]) if not done or w <= 0]
    assert not bad, f"images that did not decode: {bad}"
    screenshot(page, tmp_path)


def test_html_animation_frames_step_when_played(tmp_path):
    run = tmp_path / "run"
    args = ["run", "paper-s1", "--set", "simulation.duration=22", "--out", str(run), "--quiet"]
    assert main(args) == 0
    page = tmp_path / "flight.html"
    assert main(["animate", str(run), "--out", str(page), "--frames", "40"]) == 0
    found = probe(page, tmp_path)
    assert all(done and w > 0 for _, done, w in found["imgs"])
    before, after = found["before"], found["after"]
    assert after[2] > before[2], "the slider did not move after play"
    assert after[1] != before[1], "the frame shown did not change after play"
    assert 'class="fa ' not in page.read_text()  # the buttons do not need a CDN's icons
    screenshot(page, tmp_path)
