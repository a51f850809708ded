// Loads the dashboard of a study in progress in headless Chromium (Debian's, through
// playwright-core), checks the table values and charts, lets the study finish (the study file
// is replaced by the finished one) and checks the page fills in by itself; saves screenshots.
// usage: node dashboard_test.mjs URL CHROMIUM OUT_DIR FINISHED_DB STUDY_DB PROFILE_DIR
import assert from "node:assert/strict";
import fs from "node:fs";
import path from "node:path";
import { chromium } from "playwright-core";

const [url, executablePath, outDir, finishedDb, studyDb, profileDir] = process.argv.slice(2);
assert.ok(profileDir, "usage: node dashboard_test.mjs URL CHROMIUM OUT_DIR FINISHED_DB STUDY_DB PROFILE_DIR");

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
  page.on("console", (m) => { if (m.type() === "error") failures.push("console: " + m.text()); });
  // The page is self-contained: every request goes back to the dashboard.
  page.on("request", (r) => {
    if (!r.url().startsWith(url)) failures.push("request outside the dashboard: " + r.url());
  });

  await page.goto(url);
  await page.waitForSelector("body[data-loaded=true]", { timeout: 15000 });

  // Rows of the Table III block of a variant, as {task: [cells]}.
  async function tableIII(variant) {
    return page.evaluate((v) => {
      for (const h of document.querySelectorAll("#report h2")) {
        if (!h.textContent.startsWith("Table III: " + v + " ")) continue;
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

  // 1. In progress: CILRS has 3 of its 5 seeds, the others nothing yet.
  let cilrs = await tableIII("cilrs");
  assert.ok(cilrs, "no Table III block for cilrs");
  assert.deepEqual(cilrs.E, ["26", "44", "42", "-", "-", "37.33", "9.87", "0.26", "±24.51", "3/5 seeds"]);
  assert.equal((await tableIII("hybrid")).E.at(-1), "0/5 seeds");
  const pending = Number(await page.textContent("#jobs-pending b"));
  assert.ok(pending > 0, "a study in progress shows pending jobs, got " + pending);
  assert.equal(await page.textContent("#workers b"), "1");
  await page.screenshot({ path: path.join(outDir, "dashboard_in_progress.png"), fullPage: true });

  // 2. The study finishes: the page polls and fills in without a reload.
  fs.renameSync(finishedDb, studyDb);
  await page.waitForFunction(() => document.querySelector("#report").textContent.includes("41.20"),
                             null, { timeout: 15000 });
  cilrs = await tableIII("cilrs");
  assert.deepEqual(cilrs.E, ["26", "44", "42", "48", "46", "41.20", "8.79", "0.21", "±10.91", "5/5 seeds"]);
  assert.deepEqual(cilrs.D.slice(5, 8), ["5.60", "7.13", "1.27"]);
  const hybrid = await tableIII("hybrid");
  assert.deepEqual(hybrid.E.slice(5, 8), ["81.20", "5.40", "0.07"]);
  const std6 = await tableIII("std6");
  assert.equal(std6.E[2], "failed");
  assert.equal(std6.O.at(-1), "2/3 seeds (1 failed)");
  assert.equal(await page.textContent("#eta b"), "done");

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
  console.log("browser test passed: tables, bars and loss curves found; screenshots in " + outDir);
} finally {
  await context.close();
}
