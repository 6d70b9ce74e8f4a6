// What the browser runs (e2e.js, e2eCrossSections.js) share: their command line, Debian's chromium through
// playwright-core, and the page's status endpoint (curved-sections/status).
'use strict';

const fs = require('fs');
const os = require('os');
const path = require('path');
const { chromium } = require('playwright-core');

// The value after --name on the command line, or fallback.
function option(name, fallback) {
  const index = process.argv.indexOf(`--${name}`);
  return index > 0 && index + 1 < process.argv.length ? process.argv[index + 1] : fallback;
}

// Headless chromium in a profile folder of its own; returns { browserContext, page, userDataDir } (the caller closes
// the context and removes the folder). extra: more launch options (acceptDownloads, ...).
async function launchChromium(chromiumPath, extra = {}) {
  const userDataDir = fs.mkdtempSync(path.join(os.tmpdir(), 'curved-sections-chromium-'));
  const browserContext = await chromium.launchPersistentContext(userDataDir, {
    executablePath: chromiumPath, headless: true,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
           '--disable-background-networking', '--disable-component-update', '--disable-sync'],
    viewport: { width: 1600, height: 1000 }, deviceScaleFactor: 1, timeout: 30000, ...extra,
  });
  const page = browserContext.pages()[0] || await browserContext.newPage();
  page.setDefaultTimeout(15000);
  return { browserContext, page, userDataDir };
}

const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

// A section is settled when no update is pending and the section shown is up to date.
const settled = (s) => !s.updatePending && s.section && s.section.upToDate;

function statusHelpers(baseUrl) {
  async function getStatus() {
    const response = await fetch(new URL('curved-sections/status', baseUrl));
    if (!response.ok) throw new Error(`status endpoint answered ${response.status}`);
    return response.json();
  }

  async function waitForStatus(predicate, description, waitMs = 20000) {
    const deadline = Date.now() + waitMs;
    let last = null;
    while (Date.now() < deadline) {
      last = await getStatus();
      if (predicate(last)) return last;
      await sleep(80);
    }
    throw new Error(`timed out after ${waitMs} ms waiting for: ${description}; last message: ` +
                    `${last && JSON.stringify(last.message)}`);
  }

  return { getStatus, waitForStatus };
}

// Runs run() under a watchdog of timeoutMs and ends the process: writes result (with its seconds since started, and
// the error where run failed or took too long) to resultPath; where run failed, a screenshot of the page
// (failureScreenshot) and the server's status (getStatus) join it; closes the browser and removes its profile
// folder. browser(): { page, browserContext, userDataDir } as run left them. Exits 0 when result.ok.
function runScript(run, { result, resultPath, started, timeoutMs, failureScreenshot, getStatus, browser }) {
  const writeResult = () => {
    result.seconds = (Date.now() - started) / 1000;
    fs.writeFileSync(resultPath, JSON.stringify(result, null, 1));
  };
  const watchdog = setTimeout(() => {
    result.error = `the browser test took over ${timeoutMs} ms`;
    writeResult();
    console.error(result.error);
    process.exit(1);
  }, timeoutMs);
  run().catch(async (error) => {
    result.error = String(error && error.stack || error);
    console.error(`e2e failed: ${result.error}`);
    try {
      const { page } = browser();
      if (page) await page.screenshot({ path: failureScreenshot });
      result.failureStatus = await getStatus();
    } catch (ignored) { /* the server may be gone */ }
  }).finally(async () => {
    clearTimeout(watchdog);
    writeResult();
    const { browserContext, userDataDir } = browser();
    if (browserContext) await browserContext.close().catch(() => null);
    if (userDataDir) fs.rmSync(userDataDir, { recursive: true, force: true });
    process.exit(result.ok ? 0 : 1);
  });
}

module.exports = { launchChromium, option, runScript, sleep, settled, statusHelpers };
