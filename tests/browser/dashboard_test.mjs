// Headless Chromium (Debian's, through playwright-core) over the vabs dashboard; saves
// screenshots in OUT_DIR.
//   local:   the dashboard of a running `vabs local` study (synthetic jobs, so no episodes):
//            live progress, workers, the running jobs, Table I and the planned Table II
//            blocks.
//   fixture: `vabs dashboard` over the results tests' fixture study in progress: table values
//            and charts; then the study finishes (the file is replaced by the finished one)
//            and the page fills in by itself.
// usage: node dashboard_test.mjs local URL CHROMIUM OUT_DIR PROFILE_DIR
//        node dashboard_test.mjs fixture URL CHROMIUM OUT_DIR PROFILE_DIR FINISHED_DB STUDY_DB
import assert from "node:assert/strict";
import fs from "node:fs";
import path from "node:path";
import { chromium } from "playwright-core";

const [mode, url, executablePath, outDir, profileDir, finishedDb, studyDb] = process.argv.slice(2);
assert.ok(profileDir && (mode === "local" || (mode === "fixture" && studyDb)),
          "usage: see the head of dashboard_test.mjs");

const context = await chromium.launchPersistentContext(profileDir, {
  executablePath,
  headless: true,
  viewport: { width: 1280, height: 900 },
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
const failures = [];
try {
  const page = context.pages()[0] ?? await context.newPage();
  page.on("pageerror", (e) => failures.push("page error: " + e.message));
  page.on("console", (m) => {
    if (m.type() !== "error") return;
    // A local study's coordinator stops serving when the study ends, which may happen while
    // the page still polls: that refusal is expected, anything else is a failure.
    if (mode === "local" && /ERR_CONNECTION_REFUSED|Failed to fetch/.test(m.text())) return;
    failures.push("console: " + m.text());
  });
  // The page is self-contained: every request goes back to the dashboard.
  page.on("request", (r) => {
    if (!r.url().startsWith(url)) failures.push("request outside the dashboard: " + r.url());
  });

  await page.goto(url);
  await page.waitForSelector("body[data-loaded=true]", { timeout: 15000 });

  // Rows of the Table II block of a variant, as {task: [cells]}.
  async function tableII(variant) {
    return page.evaluate((v) => {
      for (const h of document.querySelectorAll("#report h2")) {
        if (!h.textContent.startsWith("Table II: " + v + " ")) continue;
        const rows = {};
        for (const tr of h.nextElementSibling.querySelectorAll("tbody tr")) {
          const cells = [...tr.children].map((td) => td.textContent);
          rows[cells[0]] = cells.slice(1);
        }
        return rows;
      }
      return null;
    }, variant);
  }

  const number = async (selector) => Number(await page.textContent(selector));

  if (mode === "local") {
    // The coordinator's live status: both workers connected, jobs finishing as we watch.
    await page.waitForFunction(() => document.querySelector("#workers b")?.textContent === "2",
                               null, { timeout: 20000 });
    const done = await number("#jobs-done b");
    assert.ok((await page.textContent("#eta")).includes("ETA"), "a running study shows an ETA");
    await page.waitForFunction((d) => Number(document.querySelector("#jobs-done b").textContent) > d,
                               done, { timeout: 30000 });
    assert.ok(await page.locator("#stage-evaluate").count() === 1, "per-stage progress shown");
    // The running jobs, one row each, and one of them with its progress bar (the hash chains
    // report their step; a job shows it between a heartbeat and its end).
    const heads = await (await page.waitForFunction(() => {
      const t = document.querySelector("#running-table");
      return t && t.tBodies[0].rows.length > 0 && [...t.tHead.rows[0].cells].map((c) => c.textContent);
    }, null, { timeout: 20000 })).jsonValue();
    assert.deepEqual(heads, ["job", "worker", "progress", "loss", "samples / s", "ETA", "updated"]);
    const cell = await (await page.waitForFunction(
      () => document.querySelector("#running-table td.progress .pbar")?.parentElement.textContent,
      null, { timeout: 20000 })).jsonValue();
    assert.match(cell, /^\d+\/\d+ \(\d+%\)$/, "progress cell: " + cell);
    // Table I from the study's spec; Table II blocks planned for every variant, no episodes
    // yet (the quick study's jobs are synthetic).
    const tableI = await page.$$eval("table[data-table=table1] tbody tr",
                                     (trs) => trs.map((tr) => [...tr.children].map((td) => td.textContent)));
    assert.deepEqual(tableI.map((r) => [r[0], r.at(-1)]),
                     [["rgb", "0.0"], ["priv6", "0.0"], ["std6", "200.0"], ["hybrid", "13.3"]]);
    for (const v of ["rgb", "priv6", "std6", "hybrid"]) {
      const block = await tableII(v);
      assert.ok(block, "Table II block for " + v);
      assert.equal(block.E.at(-1), "0/3 seeds");
    }
    await page.screenshot({ path: path.join(outDir, "dashboard_local_study.png"), fullPage: true });
    assert.deepEqual(failures, []);
    console.log("browser test (local study) passed: live progress and planned tables found");
    process.exitCode = 0;
  } else {
  // 1. In progress: CILRS has 3 of its 5 seeds, the others nothing yet.
  let cilrs = await tableII("cilrs");
  assert.ok(cilrs, "no Table II block for cilrs");
  assert.deepEqual(cilrs.E, ["26", "44", "42", "-", "-", "37.33", "9.87", "0.26", "±24.51", "48 %", "3/5 seeds"]);
  assert.equal((await tableII("hybrid")).E.at(-1), "0/5 seeds");
  const pending = Number(await page.textContent("#jobs-pending b"));
  assert.ok(pending > 0, "a study in progress shows pending jobs, got " + pending);
  assert.equal(await page.textContent("#workers b"), "1");
  await page.screenshot({ path: path.join(outDir, "dashboard_in_progress.png"), fullPage: true });

  // 2. The study finishes: the page polls and fills in without a reload.
  fs.renameSync(finishedDb, studyDb);
  await page.waitForFunction(() => document.querySelector("#report").textContent.includes("41.20"),
                             null, { timeout: 15000 });
  cilrs = await tableII("cilrs");
  assert.deepEqual(cilrs.E, ["26", "44", "42", "48", "46", "41.20", "8.79", "0.21", "±10.91", "62 %", "5/5 seeds"]);
  assert.deepEqual(cilrs.D.slice(5, 8), ["5.60", "7.13", "1.27"]);
  const hybrid = await tableII("hybrid");
  assert.deepEqual(hybrid.E.slice(5, 8), ["81.20", "5.40", "0.07"]);
  const std6 = await tableII("std6");
  assert.equal(std6.E[2], "failed");
  assert.equal(std6.O.at(-1), "2/3 seeds (1 failed)");
  assert.equal(await page.textContent("#eta b"), "done");
  // Failed jobs are a red segment of the progress bar, not part of the green one.
  const segment = async (id) => page.$eval(id, (e) => ({
    width: e.getBoundingClientRect().width, colour: getComputedStyle(e).backgroundColor }));
  const red = await segment("#bar-failed"), green = await segment("#bar-done");
  assert.ok(red.width > 0, "failed jobs drawn in the bar: " + JSON.stringify(red));
  assert.equal(red.colour, "rgb(198, 40, 40)");
  assert.equal(green.colour, "rgb(46, 125, 50)");

  // 3. The charts: stacked bars with drawn segments, one loss curve per trained model.
  const bars = await page.$$eval("svg.stacked-bars rect.bar-success",
                                 (rs) => rs.map((r) => Number(r.getAttribute("height"))));
  assert.equal(bars.length, 12, "one bar per variant and E/R/D/O");
  assert.ok(bars.every((h) => h > 0), "every success segment is drawn");
  const box = await page.locator("svg.stacked-bars").first().boundingBox();
  assert.ok(box && box.width > 100 && box.height > 100, "the bar chart is laid out: " + JSON.stringify(box));
  assert.equal(await page.locator("svg.loss-curves polyline").count(), 12);

  await page.screenshot({ path: path.join(outDir, "dashboard.png"), fullPage: true });
  assert.deepEqual(failures, []);
  console.log("browser test (fixture) passed: tables, bars and loss curves found; screenshots in " + outDir);
  }
} finally {
  await context.close();
}
