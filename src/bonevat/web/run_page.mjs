// Open a page in headless Chromium (the system's, never a downloaded one) through playwright-core,
// wait for the page to set window.__bonevat (a value, or a promise of one) and print one JSON line:
// { result, console: [{ type, text, url }], errors: [text] }.
//
//   node run_page.mjs --chromium /usr/bin/chromium --url http://127.0.0.1:8000/page.html
//        [--timeout 120000] [--screenshot out.png] [--screenshot2 later.png --wait2 MS]
//        [--width 960 --height 540] [--arg --flag ...] [--offline 1]
//
// --offline 1: every request to another origin than the page's is aborted and reported in errors
// ("blocked request: URL"), so a page that needs the network fails.
//
// playwright-core is resolved from $BONEVAT_NODE_ROOT (a folder with node_modules), else the cwd.
import { createRequire } from "node:module";
import path from "node:path";

const args = process.argv.slice(2);
const opt = { timeout: 120000, width: 960, height: 540, extra: [] };
for (let i = 0; i < args.length; i++) {
  const a = args[i];
  if (a === "--arg") opt.extra.push(args[++i]);
  else opt[a.replace(/^--/, "")] = args[++i];
}
const require = createRequire(path.join(process.env.BONEVAT_NODE_ROOT || process.cwd(), "package.json"));
const { chromium } = require("playwright-core");

const FLAGS = [
  "--headless=new",
  "--no-sandbox",
  "--use-angle=swiftshader",
  "--enable-unsafe-swiftshader",
  "--disable-background-networking",
  "--disable-component-update",
  "--disable-sync",
  "--no-first-run",
];

const browser = await chromium.launch({
  executablePath: opt.chromium,
  headless: true,
  args: [...FLAGS, ...opt.extra],
  timeout: 60000,
});
const out = { result: null, console: [], errors: [] };
try {
  const page = await browser.newPage({ viewport: { width: Number(opt.width), height: Number(opt.height) } });
  if (opt.offline) {
    const origin = new URL(opt.url).origin;
    await page.route("**/*", (route) => {
      const url = route.request().url();
      if (url.startsWith(origin + "/") || url.startsWith("data:") || url.startsWith("blob:")) return route.continue();
      out.errors.push(`blocked request: ${url}`);
      return route.abort("blockedbyclient");
    });
  }
  page.on("console", (m) => out.console.push({ type: m.type(), text: m.text(), url: m.location()?.url ?? "" }));
  page.on("pageerror", (e) => out.errors.push(String(e?.stack ?? e)));
  page.on("requestfailed", (r) => out.errors.push(`request failed: ${r.url()} ${r.failure()?.errorText ?? ""}`));
  page.on("response", (r) => {
    if (r.status() >= 400) out.errors.push(`HTTP ${r.status()}: ${r.url()}`);
  });
  const response = await page.goto(opt.url, { waitUntil: "load", timeout: Number(opt.timeout) });
  if (!response || response.status() >= 400) throw new Error(`${opt.url}: HTTP ${response?.status()}`);
  await page.waitForFunction(() => window.__bonevat !== undefined, null, { timeout: Number(opt.timeout), polling: 100 });
  out.result = await page.evaluate(async (ms) => {
    const late = new Promise((_, no) => setTimeout(() => no(new Error(`no result after ${ms} ms`)), ms));
    try {
      return await Promise.race([window.__bonevat, late]);
    } catch (e) {
      return { error: String(e?.stack ?? e) };
    }
  }, Number(opt.timeout));
  if (opt.screenshot) await page.screenshot({ path: opt.screenshot });
  if (opt.screenshot2) {
    await page.waitForTimeout(Number(opt.wait2 ?? 1000));
    await page.screenshot({ path: opt.screenshot2 });
  }
} catch (e) {
  out.errors.push(String(e?.stack ?? e));
} finally {
  await browser.close();
}
process.stdout.write(JSON.stringify(out) + "\n");
