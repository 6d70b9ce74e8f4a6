"""What the browser tests (test_Web.py, test_WebCrossSections.py) share: their prerequisites, the web server on a
free port, and a run of a node script (Testing/web/*.js) against it, whose result file they check."""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
WEB_TEST_DIR = REPO / "Testing" / "web"
CHROMIUM = os.environ.get("CURVED_SECTIONS_CHROMIUM", "/usr/bin/chromium")
SERVER_START_SECONDS = 90


def missingBrowserPrerequisites() -> list[str]:
    missing = []
    if importlib.util.find_spec("trame_slicer") is None:
        missing.append("trame-slicer (make web-install)")
    if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        missing.append(f"chromium at {CHROMIUM} (apt-get install chromium)")
    if shutil.which("node") is None:
        missing.append("node")
    if not (WEB_TEST_DIR / "node_modules" / "playwright-core" / "package.json").exists():
        missing.append("playwright-core (npm ci in Testing/web)")
    return missing


def skipWithoutBrowser() -> None:
    missing = missingBrowserPrerequisites()
    if missing:
        pytest.skip("browser tests need " + ", ".join(missing) + "; .ci/run installs them")


def _readLines(stream, lines: queue.Queue) -> None:
    for line in iter(stream.readline, ""):
        lines.put(line)
    stream.close()


@contextlib.contextmanager
def webServer(arguments: list[str], logPath: Path):
    """`curved-sections web` on a free port with arguments, its stderr in logPath; yields its address (the test
    fails if it announces none within SERVER_START_SECONDS), and ends it afterwards."""
    log = open(logPath, "w", encoding="utf-8")
    server = subprocess.Popen([sys.executable, "-m", "CurvedSectionsLib.cli.Cli", "web", "--port", "0", "--host",
                               "127.0.0.1", *arguments], cwd=REPO, stdout=subprocess.PIPE, stderr=log,
                              stdin=subprocess.DEVNULL, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_readLines, args=(server.stdout, lines), daemon=True).start()
    try:
        url = None
        deadline = time.monotonic() + SERVER_START_SECONDS
        while url is None and time.monotonic() < deadline and server.poll() is None:
            try:
                match = re.search(r"CurvedSections web: (http://\S+/)", lines.get(timeout=0.5))
                url = match.group(1) if match else None
            except queue.Empty:
                pass
        if url is None:
            log.flush()
            pytest.fail(f"the web server did not announce its address within {SERVER_START_SECONDS} s: "
                        f"{logPath.read_text()[-2000:]}")
        yield url
    finally:
        server.terminate()
        try:
            server.wait(timeout=15)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait(timeout=15)
        log.close()


def runBrowserScript(script: str, url: str, artifacts: Path, resultName: str, timeoutSeconds: float,
                     arguments: list[str] = ()) -> dict:
    """Runs Testing/web/<script> against url (its output in artifacts/e2e-stdout.log); returns its result file
    (artifacts/<resultName>), failing the test where it wrote none or says a step failed."""
    run = subprocess.run(["node", str(WEB_TEST_DIR / script), "--url", url, "--artifacts", str(artifacts),
                          "--chromium", CHROMIUM, "--timeout-ms", str(1000 * (timeoutSeconds - 10)), *arguments],
                         cwd=WEB_TEST_DIR, capture_output=True, text=True, timeout=timeoutSeconds,
                         stdin=subprocess.DEVNULL)
    (artifacts / "e2e-stdout.log").write_text(run.stdout + run.stderr, encoding="utf-8")
    resultPath = artifacts / resultName
    if not resultPath.exists():
        pytest.fail(f"{script} wrote no result (exit {run.returncode}): {run.stderr[-2000:]}")
    record = json.loads(resultPath.read_text(encoding="utf-8"))
    if not record.get("ok"):
        pytest.fail(f"the browser run failed: {record.get('error')} (screenshots in {artifacts})")
    return record
