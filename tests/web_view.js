// Open diffhair's web viewer in headless Chromium (playwright-core, Debian's /usr/bin/chromium,
// WebGL through SwiftShader); wait for its first frames, take two screenshots of the canvas a
// second apart, and print what the page said: {"errors": [...], "frames": N, "renderer": "..."}.
const { chromium } = require("playwright-core");
const [url, outDir] = process.argv.slice(2);  // url: the page (with ?still: no wind)
(async () => {
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium", headless: true,
    args: ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic"] });
  const errors = [];
  try {
    const page = await browser.newPage({ viewport: { width: 1024, height: 1024 } });
    page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
    page.on("pageerror", (e) => errors.push(String(e)));
    // A request Chromium cancels itself (net::ERR_ABORTED, seen for a second fetch of the model
    // while the first was read) is not a failure of the page; any other is.
    page.on("requestfailed", (r) => {
      const why = r.failure() && r.failure().errorText;
      if (why !== "net::ERR_ABORTED") errors.push(`request failed: ${r.url()} (${why})`);
    });
    await page.goto(url);
    await page.waitForFunction(() => window.diffhair && window.diffhair.ready, null, { timeout: 90000 });
    const canvas = page.locator("canvas");
    await canvas.screenshot({ path: `${outDir}/first.png` });
    await page.waitForTimeout(1000);
    await canvas.screenshot({ path: `${outDir}/second.png` });
    const frames = await page.evaluate(() => window.diffhair.frames);
    console.log(JSON.stringify({ errors, frames }));
  } catch (e) {
    console.log(JSON.stringify({ errors: [...errors, String(e)], frames: 0 }));
  } finally {
    await browser.close();
  }
})();
