// Open the Rerun web viewer in headless Chromium, wait for it to draw, save a
// screenshot, and report how much plotted colour each horizontal band of the page holds.
// usage: node check_viewer.js URL SCREENSHOT.png WAIT_S [COLOURS_JSON]
// Prints one JSON line: {"width", "height", "bands": [coloured pixels in each 1/48 of the height],
// "colours": {name: pixels within 20 of [r, g, b] per channel, below the top bar}}.
// COLOURS_JSON: {"name": [r, g, b], ...}, the series' own colours (a line of any amplitude
// draws about its panel's width in its colour; its legend swatch is ~50 pixels).
const { chromium } = require('playwright-core');
const fs = require('fs');
const zlib = require('zlib');

function decodePng(buf) {
  // PNG -> {w, h, px (RGBA)}: 8-bit RGB/RGBA, non-interlaced (what Chromium writes)
  let pos = 8, w = 0, h = 0, ctype = 0; const idat = [];
  while (pos < buf.length) {
    const len = buf.readUInt32BE(pos), type = buf.toString('ascii', pos + 4, pos + 8);
    const data = buf.subarray(pos + 8, pos + 8 + len);
    if (type === 'IHDR') { w = data.readUInt32BE(0); h = data.readUInt32BE(4); ctype = data[9];
      if (data[8] !== 8 || data[12] !== 0) throw new Error('unsupported PNG'); }
    else if (type === 'IDAT') idat.push(data);
    else if (type === 'IEND') break;
    pos += 12 + len;
  }
  const bpp = ctype === 6 ? 4 : 3, stride = w * bpp, raw = zlib.inflateSync(Buffer.concat(idat));
  const px = Buffer.alloc(w * h * 4); let prev = Buffer.alloc(stride);
  for (let y = 0; y < h; y++) {
    const f = raw[y * (stride + 1)], line = Buffer.from(raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1)));
    for (let x = 0; x < stride; x++) {
      const a = x >= bpp ? line[x - bpp] : 0, b = prev[x], c = x >= bpp ? prev[x - bpp] : 0;
      let add = 0;
      if (f === 1) add = a; else if (f === 2) add = b; else if (f === 3) add = (a + b) >> 1;
      else if (f === 4) { const p = a + b - c, pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c);
        add = pa <= pb && pa <= pc ? a : (pb <= pc ? b : c); }
      line[x] = (line[x] + add) & 255;
    }
    for (let x = 0; x < w; x++) { px[(y * w + x) * 4] = line[x * bpp]; px[(y * w + x) * 4 + 1] = line[x * bpp + 1];
      px[(y * w + x) * 4 + 2] = line[x * bpp + 2]; px[(y * w + x) * 4 + 3] = 255; }
    prev = line;
  }
  return { w, h, px };
}

function measure(png, wanted) {
  const { w, h, px } = decodePng(png);
  const bands = [];
  for (let b = 0; b < 48; b++) {
    let sat = 0;
    for (let y = Math.floor(b * h / 48); y < Math.floor((b + 1) * h / 48); y++)
      for (let x = 0; x < w; x++) {
        const i = (y * w + x) * 4, r = px[i], g = px[i + 1], bl = px[i + 2];
        if (Math.max(r, g, bl) - Math.min(r, g, bl) > 60) sat++;
      }
    bands.push(sat);
  }
  const colours = {};
  for (const [name, [cr, cg, cb]] of Object.entries(wanted)) {
    let n = 0;
    for (let y = Math.floor(0.05 * h); y < h; y++)  // below the top bar (its warning icon is orange)
      for (let x = 0; x < w; x++) {
        const i = (y * w + x) * 4;
        if (Math.abs(px[i] - cr) <= 20 && Math.abs(px[i + 1] - cg) <= 20 && Math.abs(px[i + 2] - cb) <= 20) n++;
      }
    colours[name] = n;
  }
  return { width: w, height: h, bands, colours };
}

(async () => {
  const [url, out, waitS, coloursJson, minArg] = process.argv.slice(2);
  const wanted = coloursJson ? JSON.parse(coloursJson) : {};
  const minPx = Number(minArg || 0), names = Object.keys(wanted);
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium', headless: true,
    args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist',
           '--disable-quic', '--no-first-run', '--disable-background-networking', '--disable-component-update',
           '--disable-sync'],
  });
  try {
    const page = await browser.newPage({ viewport: { width: 1280, height: 960 } });
    const t0 = Date.now(), deadline = t0 + Number(waitS) * 1000;
    await page.goto(url, { waitUntil: 'load', timeout: 60000 });
    await page.waitForSelector('canvas', { timeout: 60000 });
    // Without colours: one screenshot after WAIT_S. With them: one every 5 s until each
    // colour has more than MIN pixels or WAIT_S has passed. A software-rendered viewer
    // ingests the stream tens of seconds behind it (its top bar says so): what it has
    // drawn after a fixed wait is the first fraction of a second of the run, or less.
    let res;
    for (;;) {
      await page.waitForTimeout(names.length ? Math.min(5000, Math.max(0, deadline - Date.now())) :
                                Math.max(0, deadline - Date.now()));
      res = measure(await page.screenshot({ path: out }), wanted);
      if (Date.now() >= deadline || (names.length && names.every((n) => res.colours[n] > minPx))) break;
    }
    res.waited_s = (Date.now() - t0) / 1000;
    console.log(JSON.stringify(res));
  } finally {
    await browser.close();
  }
})().catch((e) => { console.error(String(e)); process.exit(1); });
