#!/usr/bin/env node
// End-to-end browser test of the CurvedSections web app, run by Testing/test_Web.py.
//
//   node e2e.js --url http://127.0.0.1:PORT/ --artifacts DIR [--chromium /usr/bin/chromium] [--timeout-ms 100000]
//
// Drives Debian's chromium through playwright-core: places curves by clicking on the axial slice view,
// switches to free-form, adds curves, clicks on the flattened image, reorders, drags a point, shows the distortion
// overlay, enters a bad value and downloads the outputs. Screenshots go to DIR; DIR/e2e-result.json holds, for
// each step, the server's status (GET /curved-sections/status) and what the page showed, for the Python test
// to check against the library. Exit code 0 when every step ran, 1 when one failed (the result file says which).
'use strict';

const fs = require('fs');
const path = require('path');
const { launchChromium, option, runScript, sleep, settled, statusHelpers } = require('./common.js');
const viewerSteps = require('./viewerSteps.js');

const baseUrl = option('url');
const artifacts = option('artifacts', path.join(__dirname, '..', 'artifacts', 'web'));
const chromiumPath = option('chromium', '/usr/bin/chromium');
const timeoutMs = Number(option('timeout-ms', '100000'));
const uploadVolume = option('upload-volume', null);
const uploadSegmentation = option('upload-segmentation', null);
if (!baseUrl) {
  console.error('usage: node e2e.js --url URL --artifacts DIR');
  process.exit(2);
}
fs.mkdirSync(artifacts, { recursive: true });

// Control points (R, A) of the curves, mm, placed on the axial view at its slice height. They run from
// anterior right across the ascending aorta (15, 25) and the descending aorta (-20, -30) of the phantom.
const CURVE_RA = [[32, 44], [15, 25], [-20, -30], [-40, -45]];
const CURVE_RA_2 = [[30, 46], [14, 26], [-21, -29], [-42, -44]];
const CURVE_RA_3 = [[31, 45], [15, 24], [-19, -31], [-41, -46]];
const PICK_HEIGHT_MM = 16;
const DRAG_MOVES = 4; // the ruled image's row this far along the ruling (up: +S) from the curve

const result = { steps: [], screenshots: {}, ok: false };
const started = Date.now();
let browserContext = null;
let page = null;
let userDataDir = null;

const { getStatus, waitForStatus } = statusHelpers(baseUrl);

async function viewBox(tag) {
  return page.evaluate((viewTag) => {
    const anchor = document.querySelector(`.cs-view-anchor[data-view="${viewTag}"]`);
    if (!anchor) return null;
    const box = anchor.parentElement.getBoundingClientRect();
    const image = anchor.parentElement.querySelector('img.image-display-area');
    return { x: box.x, y: box.y, width: box.width, height: box.height, src: image ? image.src : null };
  }, tag);
}

// A slice view's display coordinates (VTK: x right, y up, pixels) of an RAS point, by XYToRAS.
function rasToXY(view, ras) {
  const m = view.xyToRas;
  const c0 = [m[0][0], m[1][0], m[2][0]];
  const c1 = [m[0][1], m[1][1], m[2][1]];
  const r = [ras[0] - m[0][3], ras[1] - m[1][3], ras[2] - m[2][3]];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const a = dot(c0, c0), b = dot(c0, c1), d = dot(c1, c1), e = dot(c0, r), f = dot(c1, r);
  const det = a * d - b * b;
  return [(d * e - b * f) / det, (a * f - b * e) / det];
}

async function rasToClient(status, tag, ras) {
  const view = status.views[tag];
  const box = await viewBox(tag);
  const [x, y] = rasToXY(view, ras);
  return [box.x + x * box.width / view.dimensions[0], box.y + box.height - y * box.height / view.dimensions[1]];
}

function flattenedPixelToRas(status, i, j) {
  const m = status.section.flattenedVolume.ijkToRas;
  return [0, 1, 2].map((row) => m[row][0] * i + m[row][1] * j + m[row][3]);
}

async function clickAt([x, y]) {
  // Separate moves, press and release: the remote view throttles events, a burst could lose one.
  await page.mouse.move(x, y);
  await sleep(80);
  await page.mouse.down();
  await sleep(80);
  await page.mouse.up();
  await sleep(80);
}

async function waitForNewImage(tag, previousSrc, waitMs = 10000) {
  const deadline = Date.now() + waitMs;
  while (Date.now() < deadline) {
    const box = await viewBox(tag);
    if (box && box.src && box.src !== previousSrc) return box.src;
    await sleep(30);
  }
  throw new Error(`the ${tag} view's image did not change within ${waitMs} ms`);
}

async function screenshot(name, tag = null) {
  const file = path.join(artifacts, name);
  if (tag) {
    const box = await viewBox(tag);
    await page.screenshot({ path: file, clip: { x: box.x, y: box.y, width: box.width, height: box.height } });
    result.screenshots[name] = { view: tag, box };
  } else {
    await page.screenshot({ path: file });
    result.screenshots[name] = { view: null };
  }
  return file;
}

async function messageShown() {
  return page.evaluate(() => {
    const alert = document.querySelector('#cs-message');
    return alert ? { text: alert.innerText.trim(), level: alert.dataset.level } : null;
  });
}

async function placeCurve(points, statusBefore, curveIndex) {
  await page.click('#cs-new-curve');
  let status = await waitForStatus((s) => s.curves.length === curveIndex + 1 && s.placing,
                                   `curve ${curveIndex + 1} created, placing`);
  const heightMm = status.views.Red.sliceOffsetMm;
  const messages = [];
  for (let k = 0; k < points.length; k++) {
    await clickAt(await rasToClient(status, 'Red', [points[k][0], points[k][1], heightMm]));
    status = await waitForStatus((s) => s.curves[curveIndex].numberOfControlPoints === k + 1 && !s.updatePending,
                                 `control point ${k + 1} of curve ${curveIndex + 1} placed`);
    messages.push({ points: k + 1, status: status.message, page: await messageShown() });
  }
  await page.click('#cs-stop');
  return { heightMm, messages };
}

async function step(name, body) {
  const stepStarted = Date.now();
  const record = { name, startedMs: stepStarted - started };
  result.steps.push(record);
  Object.assign(record, await body());
  record.seconds = (Date.now() - stepStarted) / 1000;
  console.log(`step ${name}: ${record.seconds.toFixed(2)} s`);
}

async function run() {
  ({ browserContext, page, userDataDir } = await launchChromium(chromiumPath, { acceptDownloads: true }));
  const consoleErrors = [];
  page.on('pageerror', (error) => consoleErrors.push(String(error)));
  result.consoleErrors = consoleErrors;

  await step('open', async () => {
    await page.goto(baseUrl);
    await page.waitForSelector('.cs-view-anchor[data-view="Flattened"]', { state: 'attached' });
    // Every view streams an image of its element's size.
    const status = await waitForStatus((s) => ['Red', 'Green', 'Yellow', 'Flattened'].every(
      (tag) => s.views[tag].renderWindowSize[0] > 100), 'views sized');
    for (const tag of ['Red', 'Green', 'Yellow', 'ThreeD', 'Flattened']) await waitForNewImage(tag, null);
    await sleep(300);
    await screenshot('01-page-loaded.png');
    const boxes = {};
    for (const tag of ['Red', 'Green', 'Yellow', 'ThreeD', 'Flattened']) boxes[tag] = await viewBox(tag);
    return { status: await getStatus(), boxes, message: await messageShown(),
             emptyFlattenedText: await page.locator('#cs-flattened-empty').innerText() };
  });

  await step('ruled', async () => {
    const before = await getStatus();
    const placed = await placeCurve(CURVE_RA, before, 0);
    const status = await waitForStatus((s) => !s.placing && settled(s) && s.section.type === 'ruled',
                                       'ruled section computed');
    const box = await viewBox('Flattened');
    await waitForNewImage('Flattened', box.src);
    await sleep(600);
    await screenshot('02-ruled-flattened.png', 'Flattened');
    await screenshot('02-ruled-page.png');
    return { ...placed, status: await getStatus(), message: await messageShown(),
             info: await page.locator('#cs-info').innerText(), statusBeforeScreenshot: status };
  });

  await step('pick-ruled', async () => {
    const status = await getStatus();
    const matrix = status.section.flattenedVolume.ijkToRas;
    const dimensions = status.section.flattenedVolume.dimensions;
    const i = (dimensions[0] - 1) / 2;
    const j = (PICK_HEIGHT_MM - matrix[1][3]) / matrix[1][1];
    await clickAt(await rasToClient(status, 'Flattened', flattenedPixelToRas(status, i, j)));
    const picked = await waitForStatus((s) => s.pickedPoint_RAS !== null, 'a point picked on the flattened image');
    await sleep(400);
    await screenshot('03-ruled-pick-page.png');
    return { pixel: [i, j], status: picked, message: await messageShown() };
  });

  await step('freeform-one-curve', async () => {
    await page.click('#cs-type-freeform');
    const status = await waitForStatus((s) => s.sectionType === 'freeform' && !s.updatePending &&
                                       s.message.text.includes('at least 2 curves'), 'free-form refuses one curve');
    await page.waitForSelector('#cs-flattened-empty', { state: 'visible' });
    await sleep(300);
    await screenshot('04-freeform-one-curve-page.png');
    return { status, message: await messageShown(),
             emptyFlattenedText: await page.locator('#cs-flattened-empty').innerText() };
  });

  await step('freeform-two-curves', async () => {
    const placed = await placeCurve(CURVE_RA_2, await getStatus(), 1);
    const status = await waitForStatus((s) => !s.placing && settled(s) && s.section.type === 'freeform' &&
                                       s.curves.length === 2, 'free-form section through 2 curves');
    return { ...placed, status };
  });

  await step('pick-freeform', async () => {
    const status = await getStatus();
    const dimensions = status.section.flattenedVolume.dimensions;
    const pixel = [(dimensions[0] - 1) / 2, (dimensions[1] - 1) / 2];
    const previous = JSON.stringify(status.pickedPoint_RAS);
    await clickAt(await rasToClient(status, 'Flattened', flattenedPixelToRas(status, pixel[0], pixel[1])));
    const picked = await waitForStatus((s) => JSON.stringify(s.pickedPoint_RAS) !== previous,
                                       'a new point picked on the free-form image');
    return { pixel, status: picked };
  });

  await step('freeform-three-curves', async () => {
    const before = await getStatus();
    const placed = await placeCurve(CURVE_RA_3, before, 2);
    const status = await waitForStatus((s) => !s.placing && !s.updatePending && s.curves.length === 3 &&
                                       s.computeCount + (s.message.level === 'warning' ? 1 : 0) > before.computeCount,
                                       'three curves taken (computed or refused)');
    return { ...placed, status, message: await messageShown() };
  });

  await step('reorder', async () => {
    const before = await getStatus();
    const ids = before.curves.map((curve) => curve.id);
    await page.locator('.cs-curve').nth(2).locator('.cs-curve-up').click();
    const expected = JSON.stringify([ids[0], ids[2], ids[1]]);
    const status = await waitForStatus((s) => JSON.stringify(s.curves.map((c) => c.id)) === expected && settled(s) &&
                                       s.section.type === 'freeform', 'curves reordered and section recomputed');
    const box = await viewBox('Flattened');
    await waitForNewImage('Flattened', box.src).catch(() => null);
    await sleep(800);
    await screenshot('05-freeform-flattened.png', 'Flattened');
    await screenshot('05-freeform-page.png');
    return { status: await getStatus(), statusBeforeScreenshot: status, message: await messageShown(),
             curveNames: await page.locator('.cs-curve').evaluateAll((items) => items.map((e) => e.dataset.curveName)) };
  });

  await step('drag', async () => {
    // The third curve lies in the axial view's plane now: drag its second control point in steps and time,
    // for each step, the way from the moved mouse to a new flattened image in the page.
    const before = await getStatus();
    const curve = before.curves.find((c) => c.name === 'Curve 3');
    const point = curve.controlPoints_RAS[1];
    const [x, y] = await rasToClient(before, 'Red', point);
    await page.mouse.move(x - 3, y);
    await sleep(150);
    await page.mouse.move(x, y);
    await sleep(300);
    await page.mouse.down();
    await sleep(150);
    // Every image the flattened view receives, with the browser's wall-clock time (the server's is the same
    // machine's): the latency is from the mouse move to the first image after the server's update.
    await page.evaluate(() => {
      const image = document.querySelector('.cs-view-anchor[data-view="Flattened"]').parentElement
        .querySelector('img.image-display-area');
      window.csFlattenedImages = [];
      new MutationObserver(() => window.csFlattenedImages.push(Date.now()))
        .observe(image, { attributes: true, attributeFilter: ['src'] });
    });
    const moves = [];
    for (let k = 1; k <= DRAG_MOVES; k++) {
      const settledStatus = await waitForStatus((s) => !s.updatePending, 'no update pending before the move');
      await sleep(300);
      const moveStarted = Date.now();
      await page.mouse.move(x + 3 * k, y);
      const status = await waitForStatus((s) => s.computeCount > settledStatus.computeCount,
                                         `update ${k} of the drag`, 5000);
      const updatedMs = 1000 * status.lastUpdateEpochSeconds;
      const imageHandle = await page.waitForFunction(
        (after) => (window.csFlattenedImages || []).find((time) => time >= after), updatedMs, { timeout: 5000 });
      const imageAt = await imageHandle.jsonValue();
      moves.push({ imageMs: imageAt - moveStarted, serverUpdatedMs: updatedMs - moveStarted,
                   preview: status.section.preview, lastComputeSeconds: status.lastComputeSeconds,
                   lastLatencySeconds: status.lastLatencySeconds });
    }
    await page.mouse.up();
    const status = await waitForStatus((s) => settled(s) && !s.dragging && s.curves.length === 3,
                                       'full-quality section after the drag');
    return { pointBefore: point, client: [x, y], moves, status };
  });

  await step('distortion', async () => {
    // The distortion overlay: the angular distortion in colour as the flattened view's foreground, then none.
    const before = await getStatus();
    const box = await viewBox('Flattened');
    await page.locator('.v-select:has(#cs-distortion-overlay) .v-field').click();
    await page.getByRole('option', { name: /angular distortion/ }).click();
    const status = await waitForStatus((s) => s.views.Flattened.foregroundVolumeId && settled(s),
                                       'the distortion overlay in the flattened view');
    await waitForNewImage('Flattened', box.src).catch(() => null);
    await sleep(800);
    await screenshot('07-freeform-distortion-flattened.png', 'Flattened');
    const shown = await getStatus();
    await page.locator('.v-select:has(#cs-distortion-overlay) .v-field').click();
    await page.getByRole('option', { name: /no distortion overlay/ }).click();
    const cleared = await waitForStatus((s) => !s.views.Flattened.foregroundVolumeId, 'the overlay gone again');
    return { before, status: shown, statusBeforeScreenshot: status, cleared };
  });

  await step('bad-step', async () => {
    await page.fill('#cs-step', '0');
    const status = await waitForStatus((s) => !s.updatePending && s.message.text.includes('Step must be'),
                                       'a message for step 0');
    await page.waitForFunction((text) => document.querySelector('#cs-message').innerText.trim() === text,
                               status.message.text, { timeout: 5000 }).catch(() => null);
    const shown = await messageShown();
    await screenshot('06-bad-step-page.png');
    await page.fill('#cs-step', '1');
    const restored = await waitForStatus((s) => settled(s) && s.parameters.stepMm === 1 &&
                                         !s.message.text.includes('Step must'), 'step 1 again');
    return { status, message: shown, restoredMessage: restored.message };
  });

  await step('save', async () => {
    const [download] = await Promise.all([page.waitForEvent('download', { timeout: 20000 }), page.click('#cs-save')]);
    const file = path.join(artifacts, download.suggestedFilename());
    await download.saveAs(file);
    return { file, suggestedFilename: download.suggestedFilename(), bytes: fs.statSync(file).size };
  });

  result.finalStatus = await getStatus();

  await step('plane-normal-error', async () => {
    // A wrong custom normal, then back to automatic: the error goes and the section updates again.
    const before = await getStatus();
    await page.locator('.v-select:has(#cs-plane-orientation) .v-field').click();
    await page.getByRole('option', { name: /custom normal/ }).click();
    await page.fill('#cs-plane-normal', 'abc');
    const refused = await waitForStatus((s) => s.message.level === 'error' && s.message.text.includes('normal'),
                                        'the bad normal refused');
    await page.waitForFunction(() => document.querySelector('#cs-message').dataset.level === 'error',
                               null, { timeout: 5000 }).catch(() => null);
    const refusedShown = await messageShown();
    await page.locator('.v-select:has(#cs-plane-orientation) .v-field').click();
    await page.getByRole('option', { name: /automatic/ }).click();
    const cleared = await waitForStatus((s) => settled(s) && s.message.level !== 'error' &&
                                        s.computeCount > refused.computeCount, 'the section updated again');
    await page.waitForFunction(() => document.querySelector('#cs-message').dataset.level !== 'error',
                               null, { timeout: 5000 }).catch(() => null);
    return { before: before.message, refused: refused.message, refusedShown, cleared: cleared.message,
             clearedShown: await messageShown(), parameters: cleared.parameters };
  });

  await step('window-level', async () => {
    const before = await getStatus();
    // A left drag on an empty part of the axial view (away from the curves): window left-right, level up-down.
    const start = await rasToClient(before, 'Red', [-60, 60, before.views.Red.sliceOffsetMm]);
    const images = {};
    await page.evaluate(() => {
      window.csImages = {};
      for (const tag of ['Red', 'Green', 'Yellow', 'ThreeD', 'Flattened']) {
        const image = document.querySelector(`.cs-view-anchor[data-view="${tag}"]`).parentElement
          .querySelector('img.image-display-area');
        window.csImages[tag] = [];
        new MutationObserver(() => window.csImages[tag].push(Date.now()))
          .observe(image, { attributes: true, attributeFilter: ['src'] });
      }
    });
    await page.mouse.move(start[0], start[1]);
    await sleep(200);
    await page.mouse.down();
    await sleep(200);
    const moves = [];
    for (let k = 1; k <= 3; k++) {
      const previous = await getStatus();
      await sleep(150);
      const movedAt = Date.now();
      await page.mouse.move(start[0] + (40 * k) / 3, start[1] - (20 * k) / 3);
      // from the mouse move to each view's first image after the server set the new window/level
      const changedBefore = previous.windowLevel.changedEpochSeconds || 0;
      const status = await waitForStatus((s) => s.windowLevel.changedEpochSeconds > changedBefore,
                                         `the window/level of move ${k}`, 5000);
      const changedMs = 1000 * status.windowLevel.changedEpochSeconds;
      const latency = {};
      for (const tag of ['Red', 'Flattened', 'ThreeD', 'Green']) {
        const handle = await page.waitForFunction(([t, after]) => window.csImages[t].find((time) => time >= after),
                                                  [tag, changedMs], { timeout: 5000 }).catch(() => null);
        latency[tag] = handle ? (await handle.jsonValue()) - movedAt : null;
      }
      moves.push({ latency, serverMs: changedMs - movedAt, window: status.windowLevel.window });
    }
    await page.mouse.up();
    const dragged = await getStatus();
    await screenshot('08-window-level-page.png');
    const wlText = async () => page.locator('#cs-wl-text').innerText();
    const afterDragText = await wlText();
    const presets = {};
    for (const key of ['ctAngio', 'bone', 'softTissue', 'lung']) {
      await page.click(`#cs-wl-${key}`);
      // the text follows the views' pictures (Rendering.afterChangesSent): the status once it shows the new W/L too
      const status = await waitForStatus((s) => s.windowLevel.window !== (presets.last || dragged).windowLevel.window &&
        s.windowLevel.text.startsWith(`W ${s.windowLevel.window.toFixed(0)} / L ${s.windowLevel.level.toFixed(0)}`),
                                         `the ${key} preset`);
      await page.waitForFunction((text) => document.querySelector('#cs-wl-text').innerText.trim() === text,
                                 status.windowLevel.text, { timeout: 5000 }).catch(() => null);
      presets[key] = { windowLevel: status.windowLevel, text: await wlText() };
      presets.last = status;
    }
    await page.click('#cs-wl-auto');
    const auto = await waitForStatus((s) => s.windowLevel.window !== presets.last.windowLevel.window, 'automatic W/L');
    delete presets.last;
    // A left drag on the flattened view sets the same window/level.
    const flattenedBox = await viewBox('Flattened');
    const fx = flattenedBox.x + flattenedBox.width / 2, fy = flattenedBox.y + flattenedBox.height / 2;
    await page.mouse.move(fx, fy);
    await sleep(150);
    await page.mouse.down();
    await sleep(150);
    for (let k = 1; k <= 3; k++) {
      await page.mouse.move(fx + 10 * k, fy);
      await sleep(150);
    }
    await page.mouse.up();
    const fromFlattened = await waitForStatus((s) => s.windowLevel.window !== auto.windowLevel.window,
                                              'W/L from the flattened view');
    await sleep(500);
    await screenshot('09-window-level-flattened.png', 'Flattened');
    return { before: before.windowLevel, dragStart: start, moves, dragged: dragged.windowLevel, afterDragText,
             presets, auto: auto.windowLevel, fromFlattened: fromFlattened.windowLevel,
             flattenedWindowSize: fromFlattened.views.Flattened.renderWindowSize,
             redWindowSize: dragged.views.Red.renderWindowSize };
  });

  await step('probe', async () => {
    const status = await getStatus();
    const height = status.views.Red.sliceOffsetMm;
    const lumen = [15, 25, height];
    await page.mouse.move(...(await rasToClient(status, 'Red', lumen)));
    const onRed = await waitForStatus((s) => s.probe && s.probe.view === 'Red', 'a value under the mouse on Red');
    await page.waitForSelector('#cs-probe-Red');
    const redText = await page.locator('#cs-probe-Red').innerText();
    const dimensions = status.section.flattenedVolume.dimensions;
    const pixel = [Math.round((dimensions[0] - 1) / 2), Math.round((dimensions[1] - 1) / 2)];
    const flattenedClient = await rasToClient(status, 'Flattened', flattenedPixelToRas(status, pixel[0], pixel[1]));
    await page.mouse.move(...flattenedClient);
    const onFlattened = await waitForStatus((s) => s.probe && s.probe.view === 'Flattened',
                                            'a value under the mouse on the flattened view');
    await page.waitForSelector('#cs-probe-Flattened');
    const flattenedText = await page.locator('#cs-probe-Flattened').innerText();
    await sleep(200);
    await screenshot('10-probe-flattened.png', 'Flattened');
    await clickAt(await rasToClient(status, 'Red', lumen));
    const clicked = await waitForStatus((s) => s.clickProbe && s.clickProbe.view === 'Red', 'a value at a click');
    return { lumen, onRed: onRed.probe, redText, pixel, onFlattened: onFlattened.probe, flattenedText,
             clicked: clicked.clickProbe, clickText: await page.locator('#cs-click-probe').innerText(),
             status: onFlattened };
  });

  await step('wheel', async () => {
    // Five wheel steps on the axial view: which views render, and how long until the page settles.
    const before = await getStatus();
    const box = await viewBox('Red');
    await page.mouse.move(box.x + box.width * 0.8, box.y + box.height * 0.8);
    // the views settled first (their still frames, a moment after their last change, are not the wheel's)
    let counts = (await getStatus()).renderCounts;
    const settleBy = Date.now() + 10000;
    for (let stableSince = Date.now(); Date.now() - stableSince < 800 && Date.now() < settleBy;) {
      await sleep(200);
      const now = (await getStatus()).renderCounts;
      if (JSON.stringify(now) !== JSON.stringify(counts)) stableSince = Date.now();
      counts = now;
    }
    await page.evaluate(() => { window.csAnyImage = []; for (const tag of Object.keys(window.csImages)) {
      const image = document.querySelector(`.cs-view-anchor[data-view="${tag}"]`).parentElement
        .querySelector('img.image-display-area');
      new MutationObserver(() => window.csAnyImage.push([tag, Date.now()]))
        .observe(image, { attributes: true, attributeFilter: ['src'] }); } });
    const wheelStarted = Date.now();
    for (let k = 0; k < 5; k++) {
      await page.mouse.wheel(0, 100);
      await sleep(60);
    }
    // settled: no new image for 600 ms
    while (Date.now() - wheelStarted < 15000) {
      await sleep(100);
      const images = await page.evaluate(() => window.csAnyImage);
      if (Date.now() - (images.length ? images[images.length - 1][1] : wheelStarted) >= 600) break;
    }
    const images = await page.evaluate(() => window.csAnyImage);
    const after = await getStatus();
    const rendered = {};
    for (const tag of Object.keys(counts)) rendered[tag] = after.renderCounts[tag] - counts[tag];
    const settledMs = images.length ? images[images.length - 1][1] - wheelStarted : null;
    const imagesPerView = {};
    for (const [tag] of images) imagesPerView[tag] = (imagesPerView[tag] || 0) + 1;
    return { before: before.views.Red.sliceOffsetMm, after: after.views.Red.sliceOffsetMm, rendered, settledMs,
             imagesPerView };
  });

  await step('overlays', async () => {
    let status = await getStatus();
    // the page's overlays as the server last set them (the page may be a moment behind)
    await page.waitForFunction((overlays) => ['Red', 'Green', 'Yellow'].every((tag) => {
      const element = document.querySelector(`#cs-position-${tag}`);
      return element && element.innerText.trim() === overlays[tag].position;
    }), status.overlays, { timeout: 5000 }).catch(() => null);
    status = await getStatus();
    const shown = {};
    for (const tag of ['Red', 'Green', 'Yellow']) {
      shown[tag] = {};
      for (const edge of ['left', 'right', 'top', 'bottom']) {
        shown[tag][edge] = await page.locator(`#cs-orientation-${tag}-${edge}`).innerText();
      }
      shown[tag].position = await page.locator(`#cs-position-${tag}`).innerText();
    }
    const titleBox = await page.evaluate(() => {
      const anchor = document.querySelector('.cs-view-anchor[data-view="Flattened"]');
      const title = anchor.parentElement.querySelector('.cs-view-title');
      const box = title.getBoundingClientRect();
      return { x: box.x, y: box.y, width: box.width, height: box.height };
    });
    const flattenedBox = await viewBox('Flattened');
    const notes = {};
    for (const id of ['cs-ruler-note', 'cs-ruler-note-ruled', 'cs-grid-label', 'cs-distortion-legend']) {
      notes[id] = await page.locator(`#${id}`).count() ? await page.locator(`#${id}`).innerText() : null;
    }
    await screenshot('11-overlays-flattened.png', 'Flattened');
    await screenshot('11-overlays-Red.png', 'Red');
    // the grid and the distortion overlay: the grid's spacing and the overlay's colour legend
    await page.click('#cs-show-grid');
    await page.locator('.v-select:has(#cs-distortion-overlay) .v-field').click();
    await page.getByRole('option', { name: /angular distortion/ }).click();
    await waitForStatus((s) => s.views.Flattened.foregroundVolumeId && s.views.Flattened.labelVolumeId,
                        'the grid and the overlay shown', 10000);
    await page.waitForSelector('#cs-distortion-legend');
    await page.waitForSelector('#cs-grid-label');
    await sleep(800);
    for (const id of ['cs-grid-label', 'cs-distortion-legend', 'cs-legend-low', 'cs-legend-high']) {
      notes[id] = await page.locator(`#${id}`).innerText();
    }
    await screenshot('11-overlays-grid-legend-flattened.png', 'Flattened');
    await page.click('#cs-show-grid');
    await page.locator('.v-select:has(#cs-distortion-overlay) .v-field').click();
    await page.getByRole('option', { name: /no distortion overlay/ }).click();
    await waitForStatus((s) => !s.views.Flattened.foregroundVolumeId && !s.views.Flattened.labelVolumeId,
                        'the grid and the overlay gone', 10000);
    await screenshot('11-overlays-page.png');
    return { status, shown, titleBox, flattenedBox, notes };
  });

  await step('undo-delete', async () => {
    const before = await getStatus();
    await page.locator('.cs-curve').nth(1).locator('.cs-curve-delete').click();
    const deleted = await waitForStatus((s) => s.curves.length === 2 && !s.updatePending, 'a curve deleted');
    await page.waitForSelector('#cs-undo-delete');
    const deletedText = await page.locator('#cs-deleted-curve').innerText();
    await page.click('#cs-undo-delete');
    const restored = await waitForStatus((s) => s.curves.length === 3 && settled(s), 'the curve back');
    return { before: before.curves, deleted: deleted.curves, deletedText, restored: restored.curves,
             restoredSection: restored.section.upToDate };
  });

  await step('busy', async () => {
    // A free-form section at a fine step (0.063 mm), cubic, takes about a second here: the page says it is busy, and a
    // click made meanwhile (a window/level preset) is done after it, not lost.
    const before = await getStatus();
    await page.locator('.v-select:has(#cs-slab-mode) .v-field').click();
    await page.getByRole('option', { name: /maximum/ }).click();
    await page.fill('#cs-slab-thickness', '10');
    await waitForStatus((s) => settled(s) && s.parameters.slabThicknessMm === 10, 'a 10 mm MIP slab', 30000);
    await page.locator('.v-select:has(#cs-interpolation) .v-field').click();
    await page.getByRole('option', { name: 'cubic' }).click();
    await waitForStatus((s) => settled(s) && s.parameters.interpolation === 'cubic', 'cubic', 30000);
    // The indicator's fade-in ends (animationend) once it has shown for half a second: caught by a listener, not
    // by polling, which can miss a short busy spell.
    await page.evaluate(() => {
      window.csBusyShown = false;
      document.addEventListener('animationend', (event) => {
        if (event.target.id === 'cs-busy') window.csBusyShown = true;
      });
    });
    await page.fill('#cs-step', '0.063');
    const seen = await page.waitForFunction(() => window.csBusyShown, null, { timeout: 15000, polling: 50 })
      .then(() => true).catch(() => false);
    await screenshot('12-busy-page.png');
    await page.click('#cs-wl-bone');
    const done = await waitForStatus((s) => settled(s) && s.parameters.stepMm === 0.063, 'the fine section', 60000);
    const afterClick = await waitForStatus((s) => s.windowLevel.window === 1000, 'the click made while busy', 10000)
      .catch(() => null);
    await page.waitForSelector('#cs-busy', { state: 'detached', timeout: 10000 }).catch(() => null);
    const busyGone = (await page.locator('#cs-busy').count()) === 0;
    await page.fill('#cs-step', '1');
    await page.locator('.v-select:has(#cs-slab-mode) .v-field').click();
    await page.getByRole('option', { name: /thin section/ }).click();
    await page.locator('.v-select:has(#cs-interpolation) .v-field').click();
    await page.getByRole('option', { name: 'linear' }).click();
    await waitForStatus((s) => settled(s) && s.parameters.stepMm === 1 && s.parameters.slabMode === 'none' &&
                        s.parameters.interpolation === 'linear', 'step 1, no slab and linear again', 30000);
    return { seen, busyGone, lastComputeSeconds: done.lastComputeSeconds,
             windowAfter: afterClick ? afterClick.windowLevel.window : null, beforeWindow: before.windowLevel.window };
  });

  await step('rotation', async () => {
    await page.click('#cs-type-ruled');
    await waitForStatus((s) => s.sectionType === 'ruled' && settled(s), 'the ruled section again');
    const thumb = page.locator('.v-slider:has(#cs-rotation) .v-slider-thumb');
    await thumb.focus();
    for (let k = 0; k < 3; k++) await page.keyboard.press('ArrowRight');
    const turned = await waitForStatus((s) => s.parameters.rotationDeg === 3 && settled(s), 'rotation 3°');
    const label = async () => page.locator('.v-input:has(#cs-rotation) .v-label').first().innerText();
    await page.waitForFunction(() => document.querySelector('.v-input:has(#cs-rotation) .v-label')
      .innerText.includes('3°'), null, { timeout: 5000 }).catch(() => null);
    const turnedLabel = await label();
    await page.keyboard.press('Home');
    const home = await waitForStatus((s) => s.parameters.rotationDeg !== 3 && !s.updatePending, 'Home pressed');
    await page.waitForFunction(() => document.querySelector('.v-input:has(#cs-rotation) .v-label')
      .innerText.includes(' 0°'), null, { timeout: 5000 }).catch(() => null);
    return { turned: turned.parameters.rotationDeg, turnedLabel, home: home.parameters.rotationDeg,
             homeLabel: await label() };
  });

  await viewerSteps.run({ page, step, getStatus, waitForStatus, rasToClient, flattenedPixelToRas, viewBox, sleep,
                          artifacts });

  await step('layout-1366', async () => {
    await page.setViewportSize({ width: 1366, height: 768 });
    await waitForStatus((s) => s.views.Red.renderWindowSize[0] < 400, 'the views resized', 10000).catch(() => null);
    await sleep(800);
    const save = await page.locator('#cs-save').boundingBox();
    const boxes = {};
    for (const tag of ['Red', 'Green', 'Yellow', 'ThreeD', 'Flattened']) boxes[tag] = await viewBox(tag);
    const scrollHeight = await page.evaluate(() => document.documentElement.scrollHeight);
    await screenshot('13-layout-1366x768.png');
    return { save, boxes, scrollHeight, saveEnabled: await page.locator('#cs-save').isEnabled() };
  });

  if (uploadVolume && uploadSegmentation) {
    await step('upload', async () => {
      await page.setViewportSize({ width: 1600, height: 1000 });
      const before = await getStatus();
      await page.setInputFiles('#cs-upload-volume input[type=file]', uploadVolume);
      const loaded = await waitForStatus((s) => s.volume.id !== before.volume.id && settled(s), 'the uploaded volume',
                                         30000);
      await sleep(500);
      const lumen = [15, 25, loaded.views.Red.sliceOffsetMm];
      await page.mouse.move(...(await rasToClient(loaded, 'Red', lumen)));
      const probed = await waitForStatus((s) => s.probe && s.probe.view === 'Red', 'a value on the new volume');
      await page.setInputFiles('#cs-upload-segmentation input[type=file]', uploadSegmentation);
      const segmented = await waitForStatus((s) => s.views.Red.foregroundVolumeId, 'the uploaded segmentation', 30000);
      await sleep(1200);
      await screenshot('14-upload-segmentation-Red.png', 'Red');
      return { before: before.volume, loaded, probe: probed.probe, segmented, lumen,
               volumeText: await page.locator('#cs-volume-name').innerText() };
    });
  }
  await step('second-tab', async () => {
    // A second tab of the same session is read-only until it takes control; closing it gives control back.
    const before = await getStatus();
    const second = await browserContext.newPage();
    await second.goto(baseUrl);
    await second.waitForSelector('#cs-read-only', { timeout: 20000 });
    const firstVeiled = await page.locator('#cs-read-only').count();
    await second.click('#cs-new-curve', { force: true, timeout: 5000 }).catch(() => null);
    await sleep(1000);
    const afterClick = await getStatus();
    await second.click('#cs-take-control');
    await page.waitForSelector('#cs-read-only', { timeout: 10000 });
    const secondVeiledAfterTaking = await second.locator('#cs-read-only').count();
    await screenshot('15-first-tab-read-only.png');
    await second.close({ runBeforeUnload: true });
    await page.waitForSelector('#cs-read-only', { state: 'detached', timeout: 15000 }).catch(() => null);
    const owned = await waitForStatus((s) => s.ownerTab, 'the first tab in control again', 10000).catch(() => null);
    await sleep(300);
    const firstVeiledAtEnd = await page.locator('#cs-read-only').count();
    return { curvesBefore: before.curves.length, curvesAfterClick: afterClick.curves.length, firstVeiled,
             secondVeiledAfterTaking, firstVeiledAtEnd, ownerAtEnd: owned ? owned.ownerTab : null };
  });

  result.ok = true;
}

runScript(run, { result, resultPath: path.join(artifacts, 'e2e-result.json'), started, timeoutMs, getStatus,
                 failureScreenshot: path.join(artifacts, 'failure-page.png'),
                 browser: () => ({ page, browserContext, userDataDir }) });
