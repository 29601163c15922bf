/** The streaming host's pacing: ?budget= parsing, uploads spread over frames, the update throttle. */
import { describe, expect, it } from "vitest";
import { DEFAULT_BUDGET_MB } from "../../web/src/stream/budget";
import { budgetFromQuery, runPaced, UpdateThrottle } from "../../web/src/stream/pacing";

describe("?budget=", () => {
  it("absent: the default, no message", () => {
    expect(budgetFromQuery("?testhook=1")).toEqual({ mb: DEFAULT_BUDGET_MB, error: null });
    expect(DEFAULT_BUDGET_MB).toBe(192);
  });
  it("a number of MB is taken as it is", () => {
    expect(budgetFromQuery("?budget=16")).toEqual({ mb: 16, error: null });
    expect(budgetFromQuery("?a=1&budget=64.5")).toEqual({ mb: 64.5, error: null });
  });
  for (const bad of ["abc", "-5", "0", "0.5", "1e3", "", "Infinity", "100000", "12MB"]) {
    it(`refuses ${JSON.stringify(bad)} with one line naming it, and uses the default`, () => {
      const r = budgetFromQuery(`?budget=${encodeURIComponent(bad)}`);
      expect(r.mb).toBe(DEFAULT_BUDGET_MB);
      expect(r.error).toContain(`?budget=${bad} `);
      expect(r.error).toContain("using the default 192 MB");
      expect(r.error).not.toContain("\n");
    });
  }
});

describe("runPaced: uploads spread over frames", () => {
  /** A clock that each task advances by `cost` ms (what a page upload takes). */
  const frame = (count: number, cost: number, budget: number) => {
    let t = 0;
    const ran: number[] = [];
    const tasks = Array.from({ length: count }, (_, i) => () => {
      ran.push(i);
      t += cost;
    });
    const n = runPaced(tasks, budget, () => t);
    return { n, ran, left: tasks.length, spent: t };
  };
  it("stops once the frame's budget is spent, keeping the rest in order", () => {
    const r = frame(20, 1.5, 4);
    expect(r.n).toBe(3); // 0, 1.5, 3.0 < 4: three run, the fourth would start at 4.5
    expect(r.ran).toEqual([0, 1, 2]);
    expect(r.left).toBe(17);
    expect(r.spent).toBeLessThanOrEqual(4 + 1.5);
  });
  it("runs at least one task even when one costs more than the budget", () => {
    expect(frame(5, 30, 4).n).toBe(1);
  });
  it("runs everything when it fits, nothing when there is nothing", () => {
    expect(frame(3, 0.5, 4)).toMatchObject({ n: 3, left: 0 });
    expect(frame(0, 1, 4).n).toBe(0);
  });
});

describe("UpdateThrottle", () => {
  it("updates at once while still, at most every movingMs while moving", () => {
    const th = new UpdateThrottle(100);
    expect(th.due(0, true)).toBe(true);
    th.ran(0);
    expect(th.due(50, true)).toBe(false);
    expect(th.due(50, false)).toBe(true);
    expect(th.due(100, true)).toBe(true);
  });
});
