// The annotation page in Debian's Chromium (headless), driven by Playwright as a person would:
//   node tests/browser/annotate.mjs URL OUT_DIR
// Checks a frame and the plot appear, adds two segments with the keyboard and one by accepting
// proposals, types their instructions, waits for the save, screenshots the page, reloads it and reads
// the segments back. Prints a JSON report; exits non-zero with the reason when a step fails.
import { chromium } from "playwright-core";
import { writeFileSync } from "node:fs";
import { join } from "node:path";

const [url, out] = process.argv.slice(2);
const ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
  "--disable-background-networking", "--disable-component-update", "--disable-sync"];

const browser = await chromium.launch({ executablePath: "/usr/bin/chromium", args: ARGS });
const report = { steps: {} };
try {
  const page = await browser.newPage({ viewport: { width: 1400, height: 900 } });
  const errors = [];
  page.on("pageerror", (e) => errors.push(String(e)));
  const t0 = Date.now();
  await page.goto(url);
  await page.waitForFunction(() => { const i = document.getElementById("cam0"); return i && i.complete && i.naturalWidth > 0; }, null, { timeout: 10000 });
  report.frame = await page.evaluate(() => { const i = document.getElementById("cam0"); return [i.naturalWidth, i.naturalHeight]; });
  report.plot_pixels = await page.evaluate(() => {
    const c = document.getElementById("timeline"), d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
    let n = 0; for (let k = 3; k < d.length; k += 4) if (d[k] > 0) n++; return n;
  });
  const start = Date.now();
  const seekTo = async (seconds) => {  // Shift+Right is one second from the start
    await page.evaluate(() => document.activeElement && document.activeElement.blur());
    await page.keyboard.press("Home");
    for (let k = 0; k < seconds; k++) await page.keyboard.press("Shift+ArrowRight");
  };
  const label = async (text) => {
    await page.waitForSelector("input.instruction:focus", { timeout: 5000 });
    await page.keyboard.type(text);
    await page.waitForFunction((t) => document.getElementById("saved").dataset.instructions.includes(t), text, { timeout: 5000 });
    await page.keyboard.press("Escape");
    await page.keyboard.press("Escape");
  };
  // Two segments with the keyboard: [ at the start, ] at the end.
  await page.evaluate(() => document.getElementById("timeline").scrollIntoView());
  await seekTo(1); await page.keyboard.press("["); await seekTo(6); await page.keyboard.press("]");
  await label("open the sliding cabinet");
  await seekTo(10); await page.keyboard.press("["); await seekTo(14); await page.keyboard.press("]");
  await label("turn on the light switch");
  // One by accepting proposals: n goes to the next one, Enter accepts it as a boundary.
  await seekTo(15);
  await page.keyboard.press("n"); await page.keyboard.press("Enter");
  await page.keyboard.press("n"); await page.keyboard.press("n"); await page.keyboard.press("Enter");
  await label("turn the top burner knob");
  await page.waitForFunction(() => document.getElementById("saved").dataset.count === "3", null, { timeout: 5000 });
  await page.waitForFunction(() => [...document.querySelectorAll("input.instruction")].every((i) => i.value), null, { timeout: 5000 });
  report.steps.label_ms = Date.now() - start;
  await page.screenshot({ path: join(out, "annotate.png") });
  // Undo takes back the last instruction, then the last segment; redo brings both back; each saved.
  const saved = () => page.evaluate(() => JSON.parse(document.getElementById("saved").dataset.instructions));
  await page.keyboard.press("Control+z");
  await page.waitForFunction(() => JSON.parse(document.getElementById("saved").dataset.instructions)[2] === "", null, { timeout: 5000 });
  await page.keyboard.press("Control+z");
  await page.waitForFunction(() => document.getElementById("saved").dataset.count === "2", null, { timeout: 5000 });
  report.after_undo = await saved();
  await page.keyboard.press("Control+Shift+z");
  await page.keyboard.press("Control+y");
  await page.waitForFunction(() => JSON.parse(document.getElementById("saved").dataset.instructions)[2] === "turn the top burner knob", null, { timeout: 5000 });
  report.after_redo = await saved();
  await page.reload();
  await page.waitForSelector("input.instruction");
  report.after_reload = await page.evaluate(() => [...document.querySelectorAll("#segments tbody tr")].map((tr) => ({
    start: Number(tr.querySelectorAll("input.time")[0].value), end: Number(tr.querySelectorAll("input.time")[1].value),
    instruction: tr.querySelector("input.instruction").value,
  })));
  report.checks = await page.evaluate(() => [...document.querySelectorAll("#checks li")].map((li) => li.textContent));
  report.page_errors = errors;
  report.steps.total_ms = Date.now() - t0;
  writeFileSync(join(out, "report.json"), JSON.stringify(report, null, 1));
  console.log(JSON.stringify(report));
} catch (e) {
  console.error(`browser step failed: ${e.stack || e}`);
  process.exitCode = 1;
} finally {
  await browser.close();
}
