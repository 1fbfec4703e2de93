// Headless Chromium for the Godot Web export pages (the system's browser, never a downloaded one),
// through playwright-core resolved from $BONEVAT_NODE_ROOT (a folder with node_modules), else the cwd.
import { createRequire } from "node:module";
import path from "node:path";

const require = createRequire(path.join(process.env.BONEVAT_NODE_ROOT || process.cwd(), "package.json"));
const { chromium } = require("playwright-core");

export const FLAGS = [
  "--headless=new",
  "--no-sandbox",
  "--use-angle=swiftshader",
  "--enable-unsafe-swiftshader",
  "--disable-background-networking",
  "--disable-component-update",
  "--disable-sync",
  "--no-first-run",
  "--autoplay-policy=no-user-gesture-required",
];

export function launch(executablePath) {
  return chromium.launch({ executablePath, headless: true, args: FLAGS, timeout: 60000 });
}

// "--name value" pairs into an object over the defaults.
export function options(defaults) {
  const args = process.argv.slice(2);
  const opt = { ...defaults };
  for (let i = 0; i < args.length; i++) opt[args[i].replace(/^--/, "")] = args[++i];
  return opt;
}
