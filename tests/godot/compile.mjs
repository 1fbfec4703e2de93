// Compile .gdshader sources in Godot's Web export (tests/godot/host.html, served by the caller) in
// headless Chromium (the system's, never a downloaded one) through playwright-core; one browser
// session, one Godot boot, the shaders one after another. Prints one JSON line:
// { boot: [{ stream, text }], results: [{ lines, loaded, callback, ms }], errors: [text], notes: [text], ms }.
//
//   node compile.mjs --chromium /usr/bin/chromium --url http://127.0.0.1:PORT/host.html
//        --shaders sources.json [--timeout 120000] [--frames 3] [--min-ms 150]
//
// sources.json holds a JSON list of shader sources. The browser: ./chromium.mjs.
import fs from "node:fs";
import { launch, options } from "./chromium.mjs";

const opt = options({ timeout: 120000, frames: 3, "min-ms": 150 });
const sources = JSON.parse(fs.readFileSync(opt.shaders, "utf8"));
const timeout = Number(opt.timeout);
const t0 = Date.now();
const out = { boot: [], results: [], errors: [], notes: [], ms: 0 };
const browser = await launch(opt.chromium);
try {
  const page = await browser.newPage({ viewport: { width: 320, height: 320 } });
  page.on("pageerror", (e) => out.errors.push(String(e?.stack ?? e)));
  // Not fatal: the export's loader now and then aborts a request (index.pck) it made twice; a
  // missing file shows as an HTTP error or as a boot that never ends.
  page.on("requestfailed", (r) => out.notes.push(`request failed: ${r.url()} ${r.failure()?.errorText ?? ""}`));
  page.on("response", (r) => {
    if (r.status() >= 400) out.errors.push(`HTTP ${r.status()}: ${r.url()}`);
  });
  const response = await page.goto(opt.url, { waitUntil: "load", timeout });
  if (!response || response.status() >= 400) throw new Error(`${opt.url}: HTTP ${response?.status()}`);
  out.boot = await page.evaluate((ms) => window.__godot.boot(ms), timeout);
  out.boot_ms = Date.now() - t0;
  for (const code of sources) {
    const r = await page.evaluate(
      (a) => window.__godot.compile(a.code, a.frames, a.minMs, a.ms),
      { code, frames: Number(opt.frames), minMs: Number(opt["min-ms"]), ms: timeout },
    );
    out.results.push(r);
  }
} catch (e) {
  out.errors.push(String(e?.stack ?? e));
} finally {
  await browser.close();
}
out.ms = Date.now() - t0;
process.stdout.write(JSON.stringify(out) + "\n");
