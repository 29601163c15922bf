// Browser tests of the viewer against a `heightcast serve --private` server (reads need the token
// or a read ticket): the page asks for the token, lists the catalogue with thumbnails (<img> with
// ?ticket=), opens a sample (tiles with the bearer header) and follows an upload's job over
// Server-Sent Events (EventSource with ?ticket=), renews tickets, and asks again when the session's
// token is refused later; no console error but the 401s that tell the page to ask (each expected
// by its exact message and URL).
import assert from "node:assert/strict";
import { existsSync } from "node:fs";
import { join } from "node:path";
import { before, describe, test } from "node:test";
import {
  pixelStats,
  require,
  serverAndBrowser,
  TEST_DATA,
  TOKEN,
  waitReady,
  waitForDatasetNamed,
  watchConsole,
} from "./harness.mjs";

/** One page for the file: the token is kept in its sessionStorage from the first test on. */
let page = null;
let watch = null;
/** Every response the page got: { url, status, type }. */
const responses = [];

const suite = serverAndBrowser({ samples: ["jacksboro", "fractal"], privateReads: true },
                               { beforeClose: async () => page?.close() });
let server = null;
let browser = null;
let jacksboro = null;
before(async () => ({ server, browser, jacksboro } = await suite.started()));

const ready = (t) => suite.ready(t);

const state = (p) => p.evaluate(() => window.__heightcast.state());
const capture = (p) => p.evaluate(() => window.__heightcast.capture());
const pathOf = (url) => new URL(url).pathname;

describe("viewer against a --private server", () => {
  test("the page asks for the token, then lists the datasets with thumbnails and opens a sample", async (t) => {
    if (!ready(t)) return;
    // the server really is private: no token → 401, a ticket opens a GET
    assert.equal((await fetch(`${server.url}/api/datasets`)).status, 401, "reads need the token");
    const tk = await (await fetch(`${server.url}/api/read-ticket`, { headers: { Authorization: `Bearer ${TOKEN}` } })).json();
    assert.equal(tk.private, true);
    assert.equal((await fetch(`${server.url}/api/datasets?ticket=${tk.ticket}`)).status, 200, "a ticket opens a read");

    page = await browser.context.newPage();
    watch = watchConsole(page);
    page.on("response", (r) => responses.push({ url: r.url(), status: r.status(), type: r.headers()["content-type"] ?? "" }));
    // The one expected console error: the page learns the server is private from its first read of
    // the catalogue, refused with 401 (there is no unauthenticated way to ask; Chromium logs every
    // refused fetch as "Failed to load resource"). Only that message, at that URL, once.
    watch.expectError(/^Failed to load resource: the server responded with a status of 401 \(Unauthorized\)$/, /\/api\/datasets$/);
    await page.goto(`${server.url}/?testhook=1#ds=${jacksboro.id}`);
    await page.waitForSelector("#token-dialog[open]", { timeout: 20000 });
    assert.equal(await page.locator("#token-dialog").getAttribute("data-reason"), "read", "the dialog says why it asks");
    assert.match(await page.locator("#token-reason").textContent(), /private/);
    const before = await state(page);
    assert.equal(before.askingToken, true);
    assert.deepEqual(before.datasets, [], "nothing is listed before the token");
    assert.equal(await page.locator("#dataset-list img").count(), 0);

    await page.locator("#token-input").fill(TOKEN);
    await page.locator("#token-ok").click();
    const s = await waitReady(page, jacksboro.id, 90000);
    assert.equal(s.private, true, "the viewer knows the server is private");
    assert.ok(s.datasets.some((d) => d.id === jacksboro.id), "the catalogue is listed");
    assert.equal(await page.evaluate(() => sessionStorage.getItem("heightcast.token")), TOKEN, "the token is kept for the session");
    assert.deepEqual(watch.unmet(), [], "the 401 that made the page ask was seen");

    // thumbnails: every listed dataset's <img> loads, through a ticket (an <img> sends no header)
    await page.waitForFunction(
      () => {
        const rows = [...document.querySelectorAll("#dataset-list li.dataset")];
        return rows.length > 0 && rows.every((li) => {
          const img = li.querySelector("img");
          return img && img.complete && img.naturalWidth > 0;
        });
      },
      null,
      { timeout: 90000 },
    );
    const srcs = await page.locator("#dataset-list img").evaluateAll((imgs) => imgs.map((i) => i.src));
    for (const src of srcs) assert.match(src, /\/thumbnail\.png\?ticket=[0-9a-f]+\.[0-9a-f]{32}$/, `thumbnail through a ticket: ${src}`);
    const thumbs = responses.filter((r) => pathOf(r.url).endsWith("/thumbnail.png"));
    assert.ok(thumbs.length > 0 && thumbs.every((r) => r.status === 200 && r.type === "image/png"), `thumbnails served: ${JSON.stringify(thumbs)}`);

    // the sample is drawn from its tiles, none refused
    const st = pixelStats(await capture(page));
    t.diagnostic(`terrain on a private server: ${JSON.stringify(st)}`);
    assert.ok(st.std > 10 && st.distinct > 500, `terrain drawn, not blank or uniform: ${JSON.stringify(st)}`);
    const tiles = responses.filter((r) => /\/(height|color)\/\d+\/\d+\/\d+\.png$/.test(pathOf(r.url)));
    assert.ok(tiles.length > 0, "tiles were read");
    assert.deepEqual(tiles.filter((r) => r.status !== 200 && r.status !== 404), [], "no tile refused");
    const refused = responses.filter((r) => r.status === 401).map((r) => pathOf(r.url));
    assert.deepEqual(refused, ["/api/datasets"], "the catalogue's first read is the only refusal");
    assert.deepEqual(watch.errors, []);
  });

  test("an upload's job progress arrives by Server-Sent Events with a read ticket, and the new dataset opens", async (t) => {
    if (!ready(t)) return;
    assert.ok(page, "the first test opened the page");
    const file = join(TEST_DATA, "San_Fran_North.dem");
    if (!require(t, existsSync(file), `test data not found at ${file} (set HEIGHTCAST_TEST_DATA)`)) return;
    const from = responses.length;
    const requested = [];
    page.on("request", (r) => requested.push({ url: r.url(), method: r.method() }));
    await page.locator("#file-input").setInputFiles(file);
    await page.waitForFunction(() => ["done", "failed"].includes(window.__heightcast.state().upload.state), null, { timeout: 180000 });
    const up = (await state(page)).upload;
    assert.equal(up.state, "done", `upload ended ${up.state}: ${up.error}`);
    assert.equal(await page.locator("#token-dialog[open]").count(), 0, "the session's token is not asked again");

    const events = responses.slice(from).filter((r) => /^\/api\/jobs\/[0-9a-f]{16}\/events$/.test(pathOf(r.url)));
    assert.equal(events.length, 1, `one event stream: ${JSON.stringify(events)}`);
    assert.equal(events[0].status, 200);
    assert.match(events[0].type, /^text\/event-stream/);
    assert.match(new URL(events[0].url).searchParams.get("ticket") ?? "", /^[0-9a-f]+\.[0-9a-f]{32}$/, "the stream carries a ticket");
    const jobPath = pathOf(events[0].url).replace(/\/events$/, "");
    const polls = requested.filter((r) => pathOf(r.url) === jobPath);
    assert.deepEqual(polls, [], "no polling of the job: the stream delivered it");
    const via = (await state(page)).jobTransport;
    t.diagnostic(`job statuses: ${via.sse} by SSE, ${via.poll} by polling`);
    assert.ok(via.sse >= 1 && via.poll === 0, `statuses came by SSE: ${JSON.stringify(via)}`);

    const s = await waitForDatasetNamed(page, "San_Fran_North");
    assert.equal(await page.locator("#upload-progress").evaluate((e) => e.value), 1, "the progress bar ran to the end");
    const st = pixelStats(await capture(page));
    assert.ok(st.std > 10 && st.distinct > 500, `the new dataset shows terrain: ${JSON.stringify(st)}`);
    assert.ok(s.datasets.some((d) => d.id === s.dataset));
    assert.deepEqual(responses.slice(from).filter((r) => r.status === 401), [], "nothing refused after the token");
    assert.deepEqual(watch.errors, []);
  });

  test("a read ticket is renewed before it expires, and the renewed one opens reads", async (t) => {
    if (!ready(t)) return;
    assert.ok(page, "the first test opened the page");
    const asked = () => responses.filter((x) => pathOf(x.url) === "/api/read-ticket" && x.status === 200).length;
    const n0 = asked();
    const r = await page.evaluate(async () => {
      const ra = window.__heightcast.readAccess;
      const old = ra.ticketNow();
      // as if the clock stood within the renewal margin of the old ticket's expiry
      const fresh = await ra.ticket(old.expires - 1);
      const res = await fetch(ra.withTicket(`/api/datasets`, fresh), { credentials: "omit" });
      return { old: old.ticket, fresh: fresh.ticket, freshExpires: fresh.expires, oldExpires: old.expires, status: res.status };
    });
    assert.ok(r.fresh, "a ticket was fetched");
    assert.equal(asked(), n0 + 1, "a ticket near its expiry is fetched anew, not reused");
    assert.ok(r.freshExpires >= r.oldExpires, `the renewed ticket lives at least as long: ${JSON.stringify(r)}`);
    assert.equal(r.status, 200, "the renewed ticket opens a read without the header");
    assert.deepEqual(watch.errors, []);
  });

  test("a token refused while the page is open (changed on the server) is asked again, and the dataset reopens", async (t) => {
    if (!ready(t)) return;
    assert.ok(page, "the first test opened the page");
    const from = responses.length;
    // a dataset this page has not opened yet (an opened one's TileJSON and tiles are in the HTTP cache)
    const other = (await state(page)).datasets.find((d) => d.name === "fractal" && ["ready", "published"].includes(d.state));
    assert.ok(other, "the fractal sample is listed");
    const id = other.id;
    // the session's token is now wrong, as after the server's token was changed
    await page.evaluate(() => {
      sessionStorage.setItem("heightcast.token", "not-the-token-0123456789");
      window.__heightcast.readAccess.reset();
    });
    // opening asks for a read ticket first: its refusal is the one expected console error of this step
    watch.expectError(/^Failed to load resource: the server responded with a status of 401 \(Unauthorized\)$/, /\/api\/read-ticket$/);
    await page.locator(`#dataset-list li[data-id="${id}"]`).click();
    await page.waitForSelector("#token-dialog[open]", { timeout: 20000 });
    assert.equal(await page.locator("#token-dialog").getAttribute("data-reason"), "read");
    await page.locator("#token-input").fill(TOKEN);
    await page.locator("#token-ok").click();
    const s = await waitReady(page, id, 60000);
    assert.equal(s.dataset, id);
    assert.equal(await page.evaluate(() => sessionStorage.getItem("heightcast.token")), TOKEN, "the new token is kept");
    const refused = responses.slice(from).filter((r) => r.status === 401).map((r) => pathOf(r.url));
    assert.equal(refused.length, 1, `one refused read: ${refused}`);
    assert.equal(refused[0], "/api/read-ticket");
    const st = pixelStats(await capture(page));
    assert.ok(st.std > 10 && st.distinct > 500, `terrain drawn again: ${JSON.stringify(st)}`);
    assert.deepEqual(watch.unmet(), []);
    assert.deepEqual(watch.errors, []);
  });
});
