/**
 * GPU bytes of one resident page, and the budget in pages.
 *
 * A page is one tile (tileSize² samples, plus `border` texels of its neighbours on every side, so
 * a page is s = tileSize + 2·border texels a side) held as:
 * - heights and their max chain in one R32F texture (level 0 the samples, levels 1..L the max
 *   mips, as the one-texture layout does today): 4 · Σ_{k=0..L} max(1, ⌊s / 2^k⌋)² bytes with
 *   L = ⌊log2 s⌋ (the sizes texStorage3D allocates for a full chain);
 * - colour, RGBA8 without mips: 4 · s² bytes (none for a set without colour tiles).
 *
 * bytesPerPage(256) = 4 · 87,381 + 4 · 65,536 = 611,668 bytes (0.583 MiB): a 192 MiB budget holds
 * 329 pages (21.6 M samples).
 */

/** One MiB: budgets are in MiB (2^20 bytes), the unit `--budget-mb` and `?budget=` take. */
export const MIB = 1 << 20;
export const DEFAULT_BUDGET_MB = 192;

export interface PageLayout {
  /** Neighbour texels a page carries on each side (0: none). */
  border?: number;
  /** Whether the page has a colour layer (RGBA8). */
  colour?: boolean;
}

/** GPU bytes of one page (see the module comment for the formula). */
export function bytesPerPage(tileSize: number, layout: PageLayout = {}): number {
  const border = layout.border ?? 0;
  if (!Number.isInteger(tileSize) || tileSize < 1) throw new Error(`tile size must be a positive integer, got ${tileSize}`);
  if (!Number.isInteger(border) || border < 0) throw new Error(`page border must be an integer >= 0, got ${border}`);
  const s = tileSize + 2 * border;
  let texels = 0;
  for (let k = 0; s >> k >= 1; k++) texels += Math.max(1, Math.floor(s / 2 ** k)) ** 2;
  return 4 * texels + (layout.colour ?? true ? 4 * s * s : 0);
}

/** How many pages of `pageBytes` fit in `budgetMB` MiB. */
export function pagesInBudget(budgetMB: number, pageBytes: number): number {
  if (!(Number.isFinite(budgetMB) && budgetMB > 0)) throw new Error(`budget must be a positive number of MiB, got ${budgetMB}`);
  return Math.floor((budgetMB * MIB) / pageBytes);
}
