#!/usr/bin/env node
// Browser test of the page's tools (CurvedSectionsWeb/CrossSectionPanel.py), run by Testing/test_WebCrossSections.py
// against a server showing a straight tube:
//
//   node e2eCrossSections.js --url URL --artifacts DIR --segmentation LABELS.nrrd [--chromium PATH] [--timeout-ms N]
//
// Uploads the tube's label map, makes a curve from it (Curve from segmentation), undoes and redoes that, opens the
// cross-sections with the segmentation's lumen, moves the plane by the slider and by a click on the profile plot,
// plays the rotational series (and clicks the plot while it plays), stops it. DIR/e2e-cross-sections-result.json
// holds each step's server status and what the page showed.
'use strict';

const fs = require('fs');
const path = require('path');
const { launchChromium, option, runScript, sleep, settled, statusHelpers } = require('./common.js');

const baseUrl = option('url');
const artifacts = option('artifacts');
const segmentation = option('segmentation');
const chromiumPath = option('chromium', '/usr/bin/chromium');
const timeoutMs = Number(option('timeout-ms', '100000'));
if (!baseUrl || !artifacts || !segmentation) {
  console.error('usage: node e2eCrossSections.js --url URL --artifacts DIR --segmentation FILE');
  process.exit(2);
}
fs.mkdirSync(artifacts, { recursive: true });
const resultPath = path.join(artifacts, 'e2e-cross-sections-result.json');
const result = { steps: [], ok: false };
const started = Date.now();
let browserContext = null;
let page = null;
let userDataDir = null;
const { getStatus, waitForStatus } = statusHelpers(baseUrl);
const text = async (selector) => (await page.locator(selector).first().innerText()).trim();

async function viewBox(tag) {
  return page.evaluate((viewTag) => {
    const anchor = document.querySelector(`.cs-view-anchor[data-view="${viewTag}"]`);
    const box = anchor.parentElement.getBoundingClientRect();
    return { x: box.x, y: box.y, width: box.width, height: box.height };
  }, tag);
}

async function flattenedSrc() {
  return page.evaluate(() => {
    const anchor = document.querySelector('.cs-view-anchor[data-view="Flattened"]');
    const image = anchor.parentElement.querySelector('img.image-display-area');
    return image ? image.src : null;
  });
}

async function waitForNewImage(tag, previousSrc, waitMs = 3000) {
  const deadline = Date.now() + waitMs;
  while (Date.now() < deadline) {
    const src = await flattenedSrc();
    if (src && src !== previousSrc) return src;
    await sleep(30);
  }
  throw new Error(`the ${tag} view's image did not change within ${waitMs} ms`);
}

async function screenshotView(name, tag) {
  const box = await viewBox(tag);
  await page.screenshot({ path: path.join(artifacts, name), clip: box });
}

async function step(name, body) {
  const stepStarted = Date.now();
  const record = { name };
  result.steps.push(record);
  Object.assign(record, await body());
  record.seconds = (Date.now() - stepStarted) / 1000;
  console.log(`step ${name}: ${record.seconds.toFixed(2)} s`);
}

async function choose(selectId, itemText) {
  await page.click(`#${selectId}`, { force: true });
  await page.locator('.v-overlay--active .v-list-item', { hasText: itemText }).first().click();
}

async function clickPlotAt(fraction) {
  await page.locator('#cs-xs-plot').scrollIntoViewIfNeeded();
  await sleep(100);
  const box = await page.locator('#cs-xs-plot').boundingBox();
  await page.mouse.click(box.x + fraction * box.width, box.y + box.height / 2);
}

async function run() {
  ({ browserContext, page, userDataDir } = await launchChromium(chromiumPath));
  const consoleErrors = [];
  page.on('pageerror', (error) => consoleErrors.push(String(error)));
  result.consoleErrors = consoleErrors;

  await step('open', async () => {
    await page.goto(baseUrl);
    await page.waitForSelector('.cs-view-anchor[data-view="Flattened"]', { state: 'attached' });
    await waitForStatus((s) => s.views.Red.renderWindowSize[0] > 100 && s.ownerTab, 'views sized, tab in control');
    return {};
  });

  await step('curve-from-segmentation', async () => {
    await page.setInputFiles('#cs-upload-segmentation input[type=file]', segmentation);
    await waitForStatus((s) => s.views.Red.foregroundVolumeId && s.tools.segmentationCurve.labels.length,
                        'the segmentation loaded, its labels listed', 30000);
    await page.click('#cs-seg-title');
    await page.waitForSelector('#cs-seg-create:not([disabled])');
    await page.click('#cs-seg-create');
    const created = await waitForStatus((s) => s.curves.length === 1 && settled(s), 'a curve from the segmentation');
    await page.waitForSelector('#cs-seg-created');
    const createdText = await text('#cs-seg-created');
    await sleep(500);
    await page.screenshot({ path: path.join(artifacts, 'xs-01-curve-from-segmentation.png') });
    await page.click('#cs-seg-undo');
    const undone = await waitForStatus((s) => s.curves.length === 0, 'the created curve undone');
    await page.click('#cs-undo-delete');
    const redone = await waitForStatus((s) => s.curves.length === 1 && settled(s), 'the curve back');
    return { created, createdText, message: created.message, undone: undone.curves.length, redone };
  });

  await step('cross-sections', async () => {
    await page.click('#cs-seg-title'); // closed: the panel below has the room
    await page.click('#cs-xs-title');
    await choose('cs-xs-source', 'the loaded segmentation');
    const measured = await waitForStatus((s) => s.tools.crossSections.measures &&
                                         s.tools.crossSections.settings.lumenSource === 'segmentation',
                                         'the lumen measured on the cross-section');
    await page.waitForSelector('#cs-xs-plot svg');
    await page.waitForFunction(() => (document.querySelector('#cs-xs-measures') || {}).innerText, null,
                               { timeout: 5000 });
    const thumb = page.locator('.v-slider:has(#cs-xs-position) .v-slider-thumb');
    await thumb.focus();
    for (let k = 0; k < 5; k++) await page.keyboard.press('ArrowRight'); // 5 planes of 2 mm
    const slid = await waitForStatus((s) => Math.abs(s.tools.crossSections.arcLengthMm - 10) < 1e-6,
                                     'the slider at 10 mm');
    await page.waitForFunction(() => document.querySelector('#cs-xs-info').innerText.includes('at 10.0 mm'), null,
                               { timeout: 5000 });
    const slidArea = `area ${slid.tools.crossSections.measures.lumenAreaMm2.toFixed(1)} mm²`;
    await page.waitForFunction((expected) => ((document.querySelector('#cs-xs-measures') || {}).innerText || '')
      .includes(expected), slidArea, { timeout: 5000 }).catch(() => null);
    const measuresText = await text('#cs-xs-measures');
    const infoText = await text('#cs-xs-info');
    const sliderLabel = await text('.v-input:has(#cs-xs-position) .v-label');
    await page.locator('#cs-xs-image').screenshot({ path: path.join(artifacts, 'xs-02-plane.png') });
    await page.screenshot({ path: path.join(artifacts, 'xs-02-page.png') });
    // the lumen by a threshold halfway between the tube and the background
    await choose('cs-xs-source', 'a threshold');
    await page.fill('#cs-xs-threshold', '200');
    await page.locator('#cs-xs-threshold').press('Tab');
    const thresholded = await waitForStatus((s) => s.tools.crossSections.settings.lumenSource === 'threshold' &&
                                            s.tools.crossSections.settings.thresholdHu === 200 &&
                                            s.tools.crossSections.measures, 'the lumen measured by a threshold');
    // the page shows the new measures (the text of the label map's lumen stays until the state arrives)
    const thresholdArea = `area ${thresholded.tools.crossSections.measures.lumenAreaMm2.toFixed(1)} mm²`;
    await page.waitForFunction((expected) => ((document.querySelector('#cs-xs-measures') || {}).innerText || '')
      .includes(expected), thresholdArea, { timeout: 5000 }).catch(() => null);
    const thresholdMeasuresText = await text('#cs-xs-measures');
    await clickPlotAt(0.75);
    const clicked = await waitForStatus((s) => Math.abs(s.tools.crossSections.arcLengthMm - 10) > 1,
                                        'the plane moved by a click on the plot');
    await sleep(400);
    await page.locator('#cs-xs-plot').screenshot({ path: path.join(artifacts, 'xs-03-profile.png') });
    await screenshotView('xs-04-plane-in-3d.png', 'ThreeD');
    const plotBox = await page.locator('#cs-xs-plot').boundingBox();
    return { measured, slid, measuresText, infoText, clicked, plotBox, sliderLabel, thresholded,
             thresholdMeasuresText };
  });

  await step('rotations', async () => {
    await page.click('#cs-xs-title');
    await page.click('#cs-rot-title');
    await page.fill('#cs-rot-count', '6');
    await page.fill('#cs-rot-frame', '250');
    await sleep(300);
    const before = await getStatus();
    await page.click('#cs-rot-play');
    const seen = [];
    const shots = [];
    let lastSrc = await flattenedSrc();
    const deadline = Date.now() + 4000;
    while (Date.now() < deadline && (seen.length < 4 || shots.length < 2)) {
      const status = await getStatus();
      const shown = await text('#cs-rot-angle').catch(() => '');
      const shownOnView = await text('#cs-rot-angle-Flattened').catch(() => '');
      if (status.tools.rotation.playing && !seen.some((entry) => entry.angleDeg === status.tools.rotation.angleDeg)) {
        seen.push({ angleDeg: status.tools.rotation.angleDeg, text: shown, textOnView: shownOnView,
                    sectionRotationDeg: status.section.summary.parameters
                      ? status.section.summary.parameters.rotationDeg : null });
        if (shots.length < 2 && seen.length >= 2 &&
            (shots.length === 0 || status.tools.rotation.angleDeg !== shots[0].angleAfterDeg)) {
          // the frame the view streams once the server has rendered this angle (the stream lags the status)
          await waitForNewImage('Flattened', lastSrc).catch(() => null);
          await sleep(100);
          lastSrc = await flattenedSrc();
          const name = `xs-05-rotation-${shots.length + 1}.png`;
          await screenshotView(name, 'Flattened');
          const after = await getStatus();
          shots.push({ name, angleDeg: status.tools.rotation.angleDeg, angleAfterDeg: after.tools.rotation.angleDeg });
        }
      }
      await sleep(60);
    }
    // The page's input while it plays: a click on the plot moves the plane (the server is not held).
    await page.click('#cs-rot-title');
    await page.click('#cs-xs-title');
    const arcBefore = (await getStatus()).tools.crossSections.arcLengthMm;
    await page.waitForSelector('#cs-xs-plot svg');
    await clickPlotAt(0.3);
    const inputWhilePlaying = await waitForStatus((s) => Math.abs(s.tools.crossSections.arcLengthMm - arcBefore) > 1,
                                                  'a click on the plot while playing', 5000);
    await page.click('#cs-xs-title');
    await page.click('#cs-rot-title');
    await page.click('#cs-rot-stop');
    const stopped = await waitForStatus((s) => !s.tools.rotation.playing && settled(s), 'stopped');
    return { before, seen, shots, inputWhilePlaying, stopped };
  });
  result.ok = true;
}

runScript(run, { result, resultPath, started, timeoutMs, getStatus,
                 failureScreenshot: path.join(artifacts, 'xs-failure-page.png'),
                 browser: () => ({ page, browserContext, userDataDir }) });
