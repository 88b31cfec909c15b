"""The report in a real browser: headless Chromium loads every picture of the page and draws it.

Chromium is a system package (``apt-get install chromium``, in ``.ci/system-packages``); without
it the test is skipped on a user's machine and fails in CI (``ICRIT_REQUIRE_SOLVERS=1``), as the
solver tests do.
"""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest
from conftest import solvers_required

from icrit.model.case import load_case
from icrit.tools.report import write_report
from icrit.tools.run import run_case

#: The browser's flags for a machine without a display or a sandbox (CI runs as root).
HEADLESS = ["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--virtual-time-budget=10000"]


def chromium() -> str:
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        reason = "chromium is not installed: apt-get install chromium"
        if solvers_required():
            pytest.fail(f"ICRIT_REQUIRE_SOLVERS=1 but {reason}", pytrace=False)
        pytest.skip(reason)
    return path


@pytest.mark.long          # ~9 s: a browser's start; the page's content is tested fast in test_report_plots
def test_headless_chromium_loads_every_picture_and_draws_the_page(tmp_path):
    browser = chromium()
    out = tmp_path / "spall"
    run_case(load_case("spall", ["loads.flyer.value=[150.0, 0.0]", "output.snapshots=2",
                                 "output.fields=['displacement', 'stress', 'tie']"]), out, progress=False)
    write_report([out])
    page = (out / "report.html").as_uri()
    dom = subprocess.run([browser, *HEADLESS, "--dump-dom", page], capture_output=True, text=True, timeout=120)
    # The page counts its pictures once loaded (a broken one has no natural width).
    found = re.search(r'data-images="(\d+)" data-images-loaded="(\d+)"', dom.stdout)
    assert found, dom.stderr[-2000:]
    total, loaded = (int(v) for v in found.groups())
    assert total >= 5 and loaded == total
    shot = tmp_path / "page.png"
    subprocess.run([browser, *HEADLESS, "--window-size=1200,3000", f"--screenshot={shot}", page],
                   capture_output=True, text=True, timeout=120, check=True)
    from PIL import Image

    with Image.open(shot) as image:
        pixels = np.asarray(image.convert("RGB"))
    # Not blank: text, lines and pictures darken about 5 % of a page that is mostly the plots' white
    # (a page with its title alone: well under 1 %), in many colours (anti-aliased curves and fields),
    # the plots' first colour (matplotlib's tab:blue) among them.
    assert np.mean(np.any(pixels < 245, axis=2)) > 0.02
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 200
    assert np.any(np.all(pixels == (31, 119, 180), axis=2))
