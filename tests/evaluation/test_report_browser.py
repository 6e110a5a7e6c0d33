"""The HTML report laid out by a real browser (headless Chromium): nothing overflows its column.

A copy of the page gets a small script that, once everything is laid out, records every
element that sticks out of its container (tables and figures beyond the body's content box, a
cell whose content is wider than the cell, an image wider than its figure or not decoded, the
page scrolling sideways) into the DOM; ``--dump-dom`` hands it back. The report itself holds no
script: only the test's copy does.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

CHROMIUM = next((p for p in (shutil.which("chromium"), "/usr/bin/chromium", shutil.which("chromium-browser"))
                 if p and Path(p).exists()), None)

#: Run in the page after load: one JSON list of problems in <pre id=bm-layout>.
_PROBE = """<script>
window.addEventListener('load', () => {
  const bad = [], slack = 1;
  const body = document.body, bb = body.getBoundingClientRect();
  const cs = getComputedStyle(body);
  const left = bb.left + parseFloat(cs.paddingLeft), right = bb.right - parseFloat(cs.paddingRight);
  const name = e => e.tagName.toLowerCase() + (e.className ? '.' + e.className : '') +
      ' "' + (e.textContent || e.alt || '').trim().slice(0, 50) + '"';
  for (const e of document.querySelectorAll('table, figure, h1, h2, h3, p, ul, div')) {
    const r = e.getBoundingClientRect();
    if (r.right > right + slack || r.left < left - slack)
      bad.push(['outside the body', name(e), Math.round(r.left), Math.round(r.right), Math.round(right)]);
  }
  for (const e of document.querySelectorAll('td, th, figcaption, h1, h2, h3, p, code')) {
    if (e.scrollWidth > e.clientWidth + slack && getComputedStyle(e).display !== 'inline')
      bad.push(['content wider than its box', name(e), e.scrollWidth, e.clientWidth]);
  }
  for (const img of document.querySelectorAll('img')) {
    const r = img.getBoundingClientRect(), p = img.parentElement.getBoundingClientRect();
    if (!img.complete || img.naturalWidth === 0) bad.push(['image not decoded', name(img)]);
    if (r.right > p.right + slack || r.width > p.width + slack)
      bad.push(['image wider than its figure', name(img), Math.round(r.width), Math.round(p.width)]);
  }
  if (document.documentElement.scrollWidth > window.innerWidth + slack)
    bad.push(['page scrolls sideways', document.documentElement.scrollWidth, window.innerWidth]);
  const pre = document.createElement('pre');
  pre.id = 'bm-layout';
  pre.textContent = JSON.stringify({problems: bad, images: document.images.length,
                                    tables: document.querySelectorAll('table').length});
  document.body.appendChild(pre);
});
</script>"""


def _layout(page: Path, tmp_path: Path, width: int) -> dict:
    probe = tmp_path / f"probe-{width}.html"
    probe.write_text(page.read_text(encoding="utf-8").replace("</body>", _PROBE + "</body>"), encoding="utf-8")
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--disable-dev-shm-usage", f"--user-data-dir={tmp_path / f'profile-{width}'}",
           f"--window-size={width},2000", "--virtual-time-budget=10000", "--run-all-compositor-stages-before-draw",
           "--dump-dom", probe.as_uri()]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    found = re.search(r'<pre id="bm-layout">(.*?)</pre>', done.stdout, re.S)
    assert found, f"chromium returned no layout (exit {done.returncode}): {done.stderr[-800:]}"
    import html

    return json.loads(html.unescape(found.group(1)))


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (scripts/bootstrap.sh installs it)")
def test_nothing_overflows_its_column_in_a_real_browser(report_page, tmp_path):
    path, page = report_page
    assert "<script" not in page                        # the report itself stays script-free
    layout = _layout(path, tmp_path, 1280)
    assert layout["problems"] == []
    # Every embedded figure was decoded and laid out, and every table is there.
    assert layout["images"] == page.count("<img ") and layout["images"] >= 11
    assert layout["tables"] == page.count("<table")
