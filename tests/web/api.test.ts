import { describe, expect, it } from "vitest";
import { readAccess, serverMessage, toDatasetInfo, toJobStatus, withQuery } from "../../web/src/api";

describe("server messages", () => {
  it("takes FastAPI's detail string as the server's words", () => {
    expect(serverMessage(415, '{"detail":"not a USGS DEM, GeoTIFF or image: first bytes 0x00"}')).toBe(
      "not a USGS DEM, GeoTIFF or image: first bytes 0x00",
    );
  });
  it("joins validation errors and falls back to the body text, then the status", () => {
    expect(serverMessage(422, '{"detail":[{"msg":"field required"},{"msg":"bad"}]}')).toBe("field required; bad");
    expect(serverMessage(502, "Bad gateway\n")).toBe("Bad gateway");
    expect(serverMessage(500, "")).toBe("HTTP 500");
  });
});

describe("catalogue entries", () => {
  it("reads the server's dataset fields (shape list, nested source bytes, null thumbnail)", () => {
    const d = toDatasetInfo({
      id: "b49a85542dd9e77d",
      name: "jacksboro",
      state: "ready",
      shape: [[344, 403]],
      bounds: [-84.41, 36.44, -84.07, 36.73],
      source: { bytes: 1239040 },
      tilejson_url: "/api/datasets/b49a85542dd9e77d/tilejson.json",
      thumbnail_url: null,
    });
    expect(d.posts).toEqual([403, 344]);
    expect(d.bytes).toBe(1239040);
    expect(d.thumbnailUrl).toBeNull();
    expect(d.tilejsonUrl).toBe("/api/datasets/b49a85542dd9e77d/tilejson.json");
    expect(d.bounds).toEqual([-84.41, 36.44, -84.07, 36.73]);
  });
  it("fills what is missing with safe defaults", () => {
    const d = toDatasetInfo({ id: "abc" });
    expect(d.name).toBe("abc");
    expect(d.state).toBe("unknown");
    expect(d.tilejsonUrl).toBe("/api/datasets/abc/tilejson.json");
    expect(d.posts).toBeNull();
  });
  it("reads job states", () => {
    const j = toJobStatus({ id: "j1", state: "failed", progress: 0.4, message: "reading", error: "DEM record 3: bad", dataset_id: "d" });
    expect(j).toEqual({ id: "j1", state: "failed", progress: 0.4, message: "reading", error: "DEM record 3: bad", datasetId: "d" });
  });
});

describe("read tickets in URLs (a --private server)", () => {
  it("adds the ticket to a bare path, to a query, and before a fragment, encoded", () => {
    expect(withQuery("/api/datasets/ab/thumbnail.png", "ticket", "6770a1b2.ff00")).toBe("/api/datasets/ab/thumbnail.png?ticket=6770a1b2.ff00");
    expect(withQuery("http://h:1/x.png?v=2", "ticket", "a b")).toBe("http://h:1/x.png?v=2&ticket=a%20b");
    expect(withQuery("/x#frag", "ticket", "t&u")).toBe("/x?ticket=t%26u#frag");
  });

  it("leaves URLs alone while the server is not known to be private, even with a ticket at hand", () => {
    const t = { ticket: "1.2", expires: 2e9, ttl_s: 300, param: "ticket", private: false };
    expect(readAccess.isPrivate).toBe(false);
    expect(readAccess.withTicket("/api/jobs/1/events", t)).toBe("/api/jobs/1/events");
    readAccess.isPrivate = true;
    try {
      expect(readAccess.withTicket("/api/jobs/1/events", t)).toBe("/api/jobs/1/events?ticket=1.2");
      expect(readAccess.withTicket("/api/jobs/1/events", null)).toBe("/api/jobs/1/events");
    } finally {
      readAccess.isPrivate = false;
    }
  });
});

describe("a catalogue entry's height range", () => {
  // The server puts metadata.json's fields at the entry's top level (server/routes/datasets.py
  // dataset_json); the stream's box heights come from them where ranges.json is missing.
  it("reads min/max from the top level, or from a nested metadata object", () => {
    expect(toDatasetInfo({ id: "a", min: -3.5, max: 812 }).heightRange).toEqual([-3.5, 812]);
    expect(toDatasetInfo({ id: "b", metadata: { min: 10, max: 20 } }).heightRange).toEqual([10, 20]);
  });
  it("is null when either is missing, not a finite number, or they are reversed", () => {
    expect(toDatasetInfo({ id: "c" }).heightRange).toBeNull();
    expect(toDatasetInfo({ id: "d", min: 1, max: "9" }).heightRange).toBeNull();
    expect(toDatasetInfo({ id: "e", min: 5, max: 4 }).heightRange).toBeNull();
  });
});
