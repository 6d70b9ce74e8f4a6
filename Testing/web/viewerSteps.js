// Steps of the browser test for the page as a viewer (issue 24), run by e2e.js after its own steps: the latency
// from a window/level drag to the updated views, and the line measurement on the flattened image.
//
// Each step gets the e2e run's helpers (page, getStatus, waitForStatus, rasToClient, viewBox, sleep) and returns
// what the Python test checks (Testing/test_Web.py).
'use strict';

const VIEWS = ['Red', 'Green', 'Yellow', 'ThreeD', 'Flattened'];
const STEADY_MOVES = 8;
const STEADY_INTERVAL_MS = 150;
const FAST_MOVES = 30;
const FAST_INTERVAL_MS = 16; // a mouse moving at 60 events a second

async function observeImages(page) {
  await page.evaluate((tags) => {
    window.csLatencyImages = {};
    for (const tag of tags) {
      const image = document.querySelector(`.cs-view-anchor[data-view="${tag}"]`).parentElement
        .querySelector('img.image-display-area');
      window.csLatencyImages[tag] = [];
      new MutationObserver(() => window.csLatencyImages[tag].push(Date.now()))
        .observe(image, { attributes: true, attributeFilter: ['src'] });
    }
  }, VIEWS);
}

// For each move: the server's first window/level change after it, the server's sending of each view's first frame
// rendered after that change (a frame rendered before it and sent after it shows the W/L before), and the first
// image in the page after that frame was sent.
function latencies(moveTimes, changesMs, images, frameCosts) {
  return moveTimes.map((movedAt) => {
    const changed = changesMs.find((time) => time >= movedAt);
    const perView = {};
    const sent = {};
    for (const tag of VIEWS) {
      const frame = changed === undefined ? undefined : (frameCosts[tag] || []).find((cost) => cost[1] >= changed);
      sent[tag] = frame === undefined ? null : frame[0] - changed;
      const shown = frame === undefined ? undefined : images[tag].find((time) => time >= frame[0]);
      perView[tag] = shown === undefined ? null : shown - movedAt;
    }
    return { serverMs: changed === undefined ? null : changed - movedAt, views: perView, sentAfterChangeMs: sent };
  });
}

// Each view's frames of a change sent during the drag: [sent ms, render began ms, render ms, encode ms, bytes,
// columns, rows] (wall clock in ms).
function dragFrameCosts(status, dragStarted) {
  const costs = {};
  for (const [tag, frames] of Object.entries(status.frameCosts || {})) {
    costs[tag] = frames.filter((frame) => 1000 * frame[0] >= dragStarted)
      .map((frame) => [1000 * frame[0], 1000 * frame[1], ...frame.slice(2)]);
  }
  return costs;
}

async function windowLevelLatency({ page, getStatus, rasToClient, sleep }) {
  const before = await getStatus();
  const start = await rasToClient(before, 'Red', [-60, 60, before.views.Red.sliceOffsetMm]);
  await observeImages(page);
  await page.mouse.move(start[0], start[1]);
  await sleep(300);
  const statusBefore = await getStatus();
  const renderCountsBefore = statusBefore.renderCounts;
  const dragStarted = Date.now();
  await page.mouse.down();
  await sleep(200);
  // Steady: a move every STEADY_INTERVAL_MS, each one's way to every view timed.
  const steadyTimes = [];
  for (let k = 1; k <= STEADY_MOVES; k++) {
    steadyTimes.push(Date.now());
    await page.mouse.move(start[0] + 4 * k, start[1] - 2 * k);
    await sleep(STEADY_INTERVAL_MS);
  }
  await sleep(600);
  // Fast: a move every frame; the last move's way to every view says whether steps queue up.
  const fastStarted = Date.now();
  let lastMoveAt = null;
  for (let k = 1; k <= FAST_MOVES; k++) {
    lastMoveAt = Date.now();
    await page.mouse.move(start[0] + 4 * STEADY_MOVES + 2 * k, start[1] - 2 * STEADY_MOVES - k);
    await sleep(FAST_INTERVAL_MS);
  }
  await sleep(1500);
  await page.mouse.up();
  const status = await getStatus();
  const changesMs = status.windowLevel.recentChangesEpochSeconds.map((seconds) => 1000 * seconds);
  const images = await page.evaluate(() => window.csLatencyImages);
  const frameCosts = dragFrameCosts(status, dragStarted);
  const steady = latencies(steadyTimes, changesMs, images, frameCosts);
  const lastChange = changesMs[changesMs.length - 1];
  const fastSettled = {};
  for (const tag of VIEWS) {
    const frame = (frameCosts[tag] || []).find((cost) => cost[1] >= lastChange);
    const shown = frame === undefined ? [] : images[tag].filter((time) => time >= frame[0]);
    fastSettled[tag] = shown.length ? shown[0] - lastMoveAt : null;
  }
  const rendered = {};
  const changeFrames = {};
  const stillFrames = {};
  for (const tag of VIEWS) {
    rendered[tag] = status.renderCounts[tag] - renderCountsBefore[tag];
    const [after, before] = [status.frameCounts[tag], statusBefore.frameCounts[tag] || { change: 0, still: 0 }];
    changeFrames[tag] = after.change - before.change;
    stillFrames[tag] = after.still - before.still;
  }
  return { steady, fastSettled, fastMoves: FAST_MOVES, fastMs: lastMoveAt - fastStarted,
           changesDuringFast: changesMs.filter((time) => time >= fastStarted).length,
           changesDuringDrag: changesMs.filter((time) => time >= dragStarted).length, rendered, changeFrames,
           stillFrames,
           windowLevel: status.windowLevel, frameCosts };
}

// Two clicks on the flattened view place a line (the page's "Line on the flattened image"); its reading, as the
// server's status and the page say it.
async function placeLine({ page, getStatus, waitForStatus, rasToClient, flattenedPixelToRas, sleep }, ends) {
  const status = await getStatus();
  await page.click('#cs-measure-line');
  await waitForStatus((s) => s.lineMeasurement && s.lineMeasurement.placing, 'placing a line');
  for (let k = 0; k < ends.length; k++) {
    const client = await rasToClient(status, 'Flattened', flattenedPixelToRas(status, ...ends[k]));
    await page.mouse.move(client[0], client[1]);
    await sleep(150);
    await page.mouse.down();
    await sleep(80);
    await page.mouse.up();
    await waitForStatus((s) => s.lineMeasurement && s.lineMeasurement.numberOfPoints === k + 1,
                        `end ${k + 1} of the line`, 10000);
  }
  const placed = await waitForStatus((s) => !s.lineMeasurement.placing && s.lineMeasurement.surfaceLengthMm,
                                     'the line measured', 10000);
  await page.waitForFunction((text) => {
    const element = document.querySelector('#cs-line-measurement');
    return element && element.innerText.trim() === text;
  }, placed.lineMeasurement.text, { timeout: 5000 }).catch(() => null);
  const shown = await page.locator('#cs-line-measurement').innerText();
  const note = await page.locator('#cs-line-note').count() ? await page.locator('#cs-line-note').innerText() : null;
  return { ends, reading: placed.lineMeasurement, shown, note, status: placed,
           interactionModes: placed.interactionModes };
}

async function measureLine(helpers) {
  const { page, getStatus, waitForStatus, sleep } = helpers;
  const status = await getStatus();
  const [columns, rows] = status.section.flattenedVolume.dimensions;
  const middle = Math.round((columns - 1) / 2);
  // along a ruling (an image column of the ruled image), then across the image
  const alongRuling = await placeLine(helpers, [[middle, Math.round(0.25 * rows)], [middle, Math.round(0.75 * rows)]]);
  await sleep(300);
  await page.screenshot({ path: require('path').join(helpers.artifacts, '16-line-on-flattened.png') });
  const across = await placeLine(helpers, [[Math.round(0.15 * columns), Math.round(0.3 * rows)],
                                           [Math.round(0.85 * columns), Math.round(0.7 * rows)]]);
  await page.click('#cs-clear-line');
  const cleared = await waitForStatus((s) => s.lineMeasurement === null, 'the line cleared', 10000);
  return { sectionType: status.section.type, rotationDeg: status.parameters.rotationDeg, alongRuling, across,
           clearedModes: cleared.interactionModes };
}

// The viewer's steps, in e2e.js's run (its step() records each).
async function run(helpers) {
  await helpers.step('window-level-latency', async () => windowLevelLatency(helpers));
  await helpers.step('measure-line', async () => measureLine(helpers));
}

module.exports = { run, windowLevelLatency, measureLine };
