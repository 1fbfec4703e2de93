// Run a project pack in Godot's Web export (tests/godot/run.html, served by the caller) in headless
// Chromium (./chromium.mjs) until it prints "BV|done", exits, or the time runs out. Prints one JSON
// line: { lines: [{ stream, text }], done, exit, errors: [text], ms }.
//
//   node run.mjs --chromium /usr/bin/chromium --url "http://127.0.0.1:PORT/run.html?pack=/pack/x.pck"
//        [--timeout 120000]
import { launch, options } from "./chromium.mjs";

const opt = options({ timeout: 120000 });
const timeout = Number(opt.timeout);
const t0 = Date.now();
const out = { lines: [], done: false, exit: null, errors: [], ms: 0 };
const browser = await launch(opt.chromium);
try {
  const page = await browser.newPage({ viewport: { width: 128, height: 128 } });
  page.on("pageerror", (e) => out.errors.push(String(e?.stack ?? e)));
  page.on("response", (r) => {
    if (r.status() >= 400) out.errors.push(`HTTP ${r.status()}: ${r.url()}`);
  });
  const response = await page.goto(opt.url, { waitUntil: "load", timeout });
  if (!response || response.status() >= 400) throw new Error(`${opt.url}: HTTP ${response?.status()}`);
  await page.waitForFunction(() => window.__bv.done || window.__bv.error || window.__bv.exit !== null, null, {
    timeout,
    polling: 100,
  }).catch((e) => out.errors.push(`waiting for BV|done: ${e.message.split("\n")[0]}`));
  const state = await page.evaluate(() => window.__bv);
  out.lines = state.lines;
  out.done = state.done;
  out.exit = state.exit;
  if (state.error) out.errors.push(state.error);
} catch (e) {
  out.errors.push(String(e?.stack ?? e));
} finally {
  await browser.close();
}
out.ms = Date.now() - t0;
process.stdout.write(JSON.stringify(out) + "\n");
