/**
 * The refinement colour layers' bookkeeping (web/src/stream/refinement.ts): layers reserved at
 * queue time (resident + pending ≤ E), the least recently wanted unwanted tile evicted when none is
 * free, forgotten queued requests, failures dropped for good, drawn = wanted ∩ resident in order.
 */
import { describe, expect, it } from "vitest";
import { RefinementLayers } from "../../web/src/stream/refinement";

describe("refinement layers", () => {
  it("queues the selection in order with layers reserved, and draws what landed", () => {
    const r = new RefinementLayers([10, 11, 12]);
    expect(r.capacity).toBe(3);
    r.select(["a", "b"]);
    expect(r.queued).toBe(2);
    expect(r.take(1)).toEqual(["a"]);
    expect(r.take(5)).toEqual(["b"]);
    expect(r.pendingCount).toBe(2);
    expect(r.landed("b")).toBe(11);
    expect(r.drawn()).toEqual([["b", 11]]);
    expect(r.landed("a")).toBe(10);
    expect(r.drawn()).toEqual([["a", 10], ["b", 11]]); // the selection's order
    expect(r.landed("a")).toBeUndefined(); // not pending any more
    expect(() => r.select(["a", "b", "c", "d"])).toThrow(/4 refinement tiles selected, the layers hold 3/);
  });

  it("evicts the least recently wanted tile the view no longer wants, never a wanted one", () => {
    const r = new RefinementLayers([0, 1]);
    r.select(["a", "b"]);
    r.take(2);
    r.landed("a");
    r.landed("b");
    r.select(["b"]); // a unwanted
    r.select(["b", "c"]); // c needs a layer: a's
    expect(r.take(9)).toEqual(["c"]);
    expect(r.residentCount).toBe(1);
    expect(r.landed("c")).toBe(0);
    expect(r.drawn()).toEqual([["b", 1], ["c", 0]]);
    // both wanted, no layer for d: it waits (nothing evicted)
    r.select(["b", "c"]);
    r.fill();
    expect(r.queued).toBe(0);
    // the older unwanted of two goes first
    r.select(["c"]); // b last wanted one selection before c
    r.select([]);
    r.select(["d"]);
    expect(r.take(9)).toEqual(["d"]);
    expect(r.landed("d")).toBe(1); // b's layer: b was wanted longest ago
    expect(r.drawn()).toEqual([["d", 1]]);
    expect(r.residentCount).toBe(2); // c kept as a cache
  });

  it("forgets queued requests a new selection does not want; in-flight ones land as the first evictable", () => {
    const r = new RefinementLayers([0, 1]);
    r.select(["a", "b"]);
    expect(r.take(1)).toEqual(["a"]); // a in flight, b queued
    r.select(["c"]); // b forgotten (layer back), a still in flight holds one
    expect(r.take(9)).toEqual(["c"]);
    expect(r.pendingCount).toBe(2);
    r.select(["c", "e"]); // no layer for e: a holds it
    expect(r.queued).toBe(0);
    expect(r.landed("a")).toBe(0); // lands, unwanted
    r.fill(); // a is evicted for e
    expect(r.take(9)).toEqual(["e"]);
    expect(r.residentCount).toBe(0);
  });

  it("drops a failed tile for good and frees its layer", () => {
    const r = new RefinementLayers([5]);
    r.select(["a"]);
    r.take(1);
    r.failed("a");
    expect(r.isFailed("a")).toBe(true);
    expect(r.failedCount).toBe(1);
    expect(r.pendingCount).toBe(0);
    r.select(["a"]);
    expect(r.queued).toBe(0); // not asked again
    r.select(["b"]);
    expect(r.take(1)).toEqual(["b"]);
    expect(r.landed("b")).toBe(5);
  });
});
