"""The critique widget in a real browser: JupyterLab on a free localhost port, headless
Chromium driven by Playwright. Skipped where Chromium or Playwright is missing.

The test takes a screenshot of the widget; it writes it to the path in the environment
variable ``CRITIQUE_SCREENSHOT`` if that is set (the README's
``figures/critique_widget.png`` is made with
``CRITIQUE_SCREENSHOT=$PWD/figures/critique_widget.png make test-slow``), and otherwise
nowhere, so that running the tests never changes a tracked file."""

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
import uuid
from pathlib import Path

import nbformat
import numpy as np
import pytest

from critique.atomic import write_bytes
from critique.sessions import load_session
from critique.widget import resume

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOK = ROOT / "notebooks" / "00_teach_it_yourself.ipynb"
CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
STEP, UNIT, GOOD, BAD = 3, 1, 7, 8

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def lab(tmp_path):
    """A JupyterLab server on a temporary root holding a copy of the notebook (the person's
    mode: SCRIPTED = False, the session in <root>/sessions/map1); stopped in any case."""
    if not CHROMIUM.exists():
        pytest.skip(f"Chromium is missing ({CHROMIUM}): apt-get install -y chromium")
    pytest.importorskip("playwright.sync_api", reason="Playwright is not installed")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nb.cells[1].source = ("QUICK = True\nSEED = 0\nOUT_DIR = '.'\nSCRIPTED = False")
    nb.cells = [c for c in nb.cells if "injected-parameters" not in c.metadata.get("tags", [])]
    nb.metadata.pop("widgets", None)  # no saved widget views: only the live one
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
    nbformat.write(nb, tmp_path / NOTEBOOK.name)
    port, token = _free_port(), uuid.uuid4().hex
    log = open(tmp_path / "server.log", "wb")  # closed in the finally
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg",
           "JUPYTER_CONFIG_DIR": str(tmp_path / ".jupyter-config")}
    server = subprocess.Popen(
        [sys.executable, "-m", "jupyterlab", "--no-browser", "--ServerApp.ip=127.0.0.1",
         f"--ServerApp.port={port}", "--ServerApp.port_retries=0",
         f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={tmp_path}",
         "--allow-root", "--LabApp.extension_manager=readonly"],
        cwd=tmp_path, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        url = f"http://127.0.0.1:{port}"
        for _ in range(240):
            with contextlib.suppress(OSError):
                urllib.request.urlopen(f"{url}/api/status?token={token}", timeout=2)
                break
            if server.poll() is not None:
                pytest.fail(f"the Jupyter server exited with {server.returncode}: "
                            f"{(tmp_path / 'server.log').read_text()[-2000:]}")
            time.sleep(0.5)
        else:
            pytest.fail("the Jupyter server did not answer within 120 s")
        yield url, token, tmp_path
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(server.pid, signal.SIGTERM)
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait()
        log.close()


@pytest.fixture
def page(lab):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            yield page
        finally:
            with contextlib.suppress(Exception):  # what the page showed, for a failure
                page.screenshot(path=lab[2] / "last_page.png")
            browser.close()


def test_a_person_critiques_in_jupyterlab(lab, page):
    url, token, root = lab
    page.set_default_timeout(180_000)
    page.goto(f"{url}/lab/tree/{NOTEBOOK.name}?token={token}")
    page.wait_for_selector(".jp-Notebook .jp-Cell")
    page.locator(".jp-StatusBar-Item", has_text="Python (critique) | Idle").wait_for()
    page.locator(".jp-Notebook .jp-Cell").first.click()
    for _ in range(len(nbformat.read(root / NOTEBOOK.name, as_version=4).cells)):
        page.keyboard.press("Shift+Enter")  # run the cell, go to the next one
    widget = page.locator(".critique-widget")
    widget.wait_for()
    page.locator(".critique-table", has_text="0 label(s)").wait_for()
    folder = root / "sessions" / "map1"
    assert load_session(folder).history == []

    for _ in range(STEP):  # scrub: each click waits for the kernel's redraw
        page.locator(".critique-forward-button").click()
    page.locator(".critique-slider .widget-readout", has_text=str(STEP)).wait_for()
    page.locator(".critique-decision button", has_text=f"unit {UNIT}").click()
    page.locator(f".critique-map-unit-{UNIT}").click()  # on the map: the unit itself
    page.locator(".critique-message", has_text=f"unit {UNIT} cannot attack itself").wait_for()
    page.locator(f".critique-map-unit-{GOOD}").click()  # on the map ("mark good")
    page.locator(".critique-table", has_text="1 label(s)").wait_for()
    page.locator(f".critique-bad-{BAD}").click()  # a per-target button
    page.locator(".critique-table", has_text="2 label(s)").wait_for()
    shown = resume(folder)  # the saved battle on screen, recorded again
    row = shown.critic.row(STEP, UNIT)
    features = shown.critic.recording.trajectories.features[row]

    page.locator(".critique-learn-button").click()
    page.locator(".critique-result", has_text="validated value").wait_for(timeout=600_000)
    page.locator(".critique-message", has_text="stage 1 learned").wait_for()  # and saved
    value = float(page.locator(".critique-value").inner_text())
    record = load_session(folder)
    assert len(record.history) == 1 and record.history[0]["value"] == pytest.approx(value,
                                                                                     abs=0.06)
    assert record.label_log == [(1, STEP, UNIT, GOOD, True), (1, STEP, UNIT, BAD, False)]
    assert len(record.critiques) == 1
    np.testing.assert_array_equal(record.critiques.features[0], features)
    assert record.critiques.plus[0, GOOD] and record.critiques.minus[0, BAD]
    assert record.critiques.n_labels == 2 and record.labels == [] and record.undo_log == []

    # the screenshot for the README: the next battle, one unit picked, a target marked good
    page.locator(".critique-forward-button").click()
    page.locator(".critique-slider .widget-readout", has_text="1").wait_for()
    page.locator(f".critique-map-unit-{GOOD}").click()
    page.locator(".critique-table", has_text="1 label(s)").wait_for()
    news = page.get_by_role("button", name="No")  # JupyterLab's news prompt, if it shows
    if news.count():
        news.first.click()
    time.sleep(1.0)  # let the new frame image paint
    shot = widget.screenshot()
    assert shot.startswith(b"\x89PNG")
    if os.environ.get("CRITIQUE_SCREENSHOT"):
        write_bytes(os.environ["CRITIQUE_SCREENSHOT"], shot)
