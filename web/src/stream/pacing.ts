/**
 * The streaming host's pacing (pure): the GPU budget from the page's query, page uploads spread
 * over frames, and residency updates throttled while the camera moves.
 *
 * Units: budgets in MiB (`budget.ts`), times in milliseconds of the clock passed in
 * (`performance.now()` in the viewer).
 */
import { DEFAULT_BUDGET_MB } from "./budget";

/** The smallest and largest `?budget=` the viewer takes, MiB. */
export const MIN_BUDGET_MB = 1;
export const MAX_BUDGET_MB = 65536;

export interface BudgetChoice {
  /** The budget to use, MiB. */
  mb: number;
  /** Why the query's value was not used (one line), or null. */
  error: string | null;
}

/**
 * The GPU budget a page's query asks for (`?budget=MB`, MiB): the default when absent; a value
 * that is not a number in [MIN_BUDGET_MB, MAX_BUDGET_MB] gives the default and one line naming it.
 */
export function budgetFromQuery(search: string): BudgetChoice {
  const raw = new URLSearchParams(search).get("budget");
  if (raw === null) return { mb: DEFAULT_BUDGET_MB, error: null };
  const t = raw.trim();
  const mb = /^[0-9]*\.?[0-9]+$/.test(t) ? Number(t) : NaN;
  if (!(Number.isFinite(mb) && mb >= MIN_BUDGET_MB && mb <= MAX_BUDGET_MB)) {
    return {
      mb: DEFAULT_BUDGET_MB,
      error: `?budget=${raw} is not a GPU budget in MB (a number from ${MIN_BUDGET_MB} to ${MAX_BUDGET_MB}); using the default ${DEFAULT_BUDGET_MB} MB`,
    };
  }
  return { mb, error: null };
}

/**
 * Run `tasks` in order from the front of the array (removing those run) until `budgetMs` of
 * `now()` have passed since the call, at least one task when any is there: the uploads of one
 * frame. Returns how many ran.
 */
export function runPaced(tasks: (() => void)[], budgetMs: number, now: () => number): number {
  const t0 = now();
  let n = 0;
  while (tasks.length > 0) {
    if (n > 0 && now() - t0 >= budgetMs) break;
    tasks.shift()!();
    n++;
  }
  return n;
}

/**
 * When to run the next residency update: at once when the view is still (or the resident set
 * changed), at most every `movingMs` while the camera moves (an update visits the wanted tree:
 * milliseconds on a big set).
 */
export class UpdateThrottle {
  private last = -Infinity;
  constructor(readonly movingMs = 120) {}

  /** Whether an update is due at `t` (`moving`: the view changed within the last frame or two). */
  due(t: number, moving: boolean): boolean {
    return !moving || t - this.last >= this.movingMs;
  }

  ran(t: number): void {
    this.last = t;
  }
}
