// A "looks done" proposal in Debian's Chromium (headless), driven by Playwright:
//   node tests/browser/looks_done.mjs URL
// Marks a start with the keyboard, steps with n to the first proposal the completion detector made,
// accepts it as the end with Enter, and reads back the new segment: its end is the proposal's time and
// its instruction the task the detector saw completed, already filled in and saved. Prints a JSON
// report; exits non-zero with the reason when a step fails.
import { chromium } from "playwright-core";

const [url] = process.argv.slice(2);
const ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
  "--disable-background-networking", "--disable-component-update", "--disable-sync"];

const browser = await chromium.launch({ executablePath: "/usr/bin/chromium", args: ARGS });
try {
  const page = await browser.newPage({ viewport: { width: 1400, height: 900 } });
  const errors = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  await page.goto(url);
  await page.waitForSelector("#cam0");
  const done = await page.evaluate(async () => (await (await fetch("/api/state")).json()).recordings[0].proposals.filter((p) => p.instruction));
  if (!done.length) throw new Error("the server proposed no 'looks done' boundary");
  const target = done[0];
  await page.keyboard.press("Home");
  await page.keyboard.press("[");
  let shown = "";
  for (let k = 0; k < 200 && !shown.includes("looks done"); k++) {
    await page.keyboard.press("n");
    shown = await page.textContent("#proposal");
  }
  await page.keyboard.press("Enter");
  await page.waitForFunction(() => document.getElementById("saved").dataset.count === "1", null, { timeout: 5000 });
  const segment = await page.evaluate(() => {
    const tr = document.querySelector("#segments tbody tr");
    return { end: Number(tr.querySelectorAll("input.time")[1].value), instruction: tr.querySelector("input.instruction").value };
  });
  const saved = await page.evaluate(() => JSON.parse(document.getElementById("saved").dataset.instructions));
  console.log(JSON.stringify({ target, shown, segment, saved, page_errors: errors }));
} catch (e) {
  console.error(`browser step failed: ${e.stack || e}`);
  process.exitCode = 1;
} finally {
  await browser.close();
}
