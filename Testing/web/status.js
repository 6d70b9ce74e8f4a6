// The page's status endpoint (curved-sections/status), shared by the browser runs (e2e.js, e2eCrossSections.js).
'use strict';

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

module.exports = { sleep, settled, statusHelpers };
