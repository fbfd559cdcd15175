// Open the Rerun web viewer in headless Chromium, wait for it to draw, save a
// screenshot, and report how much plotted colour each horizontal band of the page holds.
// usage: node check_viewer.js URL SCREENSHOT.png WAIT_S
// Prints one JSON line: {"width", "height", "bands": [coloured pixels in each 1/48 of the height]}.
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

(async () => {
  const [url, out, waitS] = process.argv.slice(2);
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium', headless: true,
    args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist',
           '--disable-quic', '--no-first-run', '--disable-background-networking', '--disable-component-update',
           '--disable-sync'],
  });
  try {
    const page = await browser.newPage({ viewport: { width: 1280, height: 960 } });
    await page.goto(url, { waitUntil: 'load', timeout: 60000 });
    await page.waitForSelector('canvas', { timeout: 60000 });
    await page.waitForTimeout(Number(waitS) * 1000);
    const png = await page.screenshot({ path: out });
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
    console.log(JSON.stringify({ width: w, height: h, bands }));
  } finally {
    await browser.close();
  }
})().catch((e) => { console.error(String(e)); process.exit(1); });
