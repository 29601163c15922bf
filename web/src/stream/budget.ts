/**
 * GPU bytes of one resident page, and the budget in pages (docs/imagery.md "Budget"; the twin of
 * server/headless/stream/budget.py).
 *
 * A page is one tile (tileSize² samples, plus `border` texels of its neighbours on every side, so
 * a page is s = tileSize + 2·border texels a side) held as:
 * - heights and their max chain in one R32F texture (level 0 the samples, levels 1..L the max
 *   mips): 4 · Σ_{k=0..L} max(1, ⌊s / 2^k⌋)² bytes with L = ⌊log2 s⌋ (the sizes texStorage3D
 *   allocates for a full chain);
 * - colour, RGBA8 with all its mip levels (the CPU-built 2 × 2 means of stream/colour_mips.ts):
 *   the same 4 · Σ texels (none for a page without a colour layer).
 *
 * bytesPerPage(256) = 349,524 + 349,524 = 699,048 bytes (0.667 MiB): a 192 MiB budget holds
 * 288 pages. A set whose colour goes finer than its heights (TileJSON color_maxzoom > maxzoom)
 * also keeps E = L refinement colour layers (`pageLayers`).
 */

/** One MiB: budgets are in MiB (2^20 bytes), the unit `--budget-mb` and `?budget=` take. */
export const MIB = 1 << 20;
export const DEFAULT_BUDGET_MB = 192;

export interface PageLayout {
  /** Neighbour texels a page carries on each side (0: none). */
  border?: number;
  /** Whether the page has a colour layer (RGBA8 with mips; default true). */
  colour?: boolean;
}

/** 4 · Σ_k max(1, ⌊s / 2^k⌋)²: the bytes of one s × s layer of 4-byte texels with its full mip chain. */
function chainBytes(s: number): number {
  let texels = 0;
  for (let k = 0; s >> k >= 1; k++) texels += Math.max(1, Math.floor(s / 2 ** k)) ** 2;
  return 4 * texels;
}

function side(tileSize: number, border: number): number {
  if (!Number.isInteger(tileSize) || tileSize < 1) throw new Error(`tile size must be a positive integer, got ${tileSize}`);
  if (!Number.isInteger(border) || border < 0) throw new Error(`page border must be an integer >= 0, got ${border}`);
  return tileSize + 2 * border;
}

/** GPU bytes of one colour layer with its mips (349,524 for T = 256): a refinement layer's cost. */
export function colourLayerBytes(tileSize: number, layout: Pick<PageLayout, "border"> = {}): number {
  return chainBytes(side(tileSize, layout.border ?? 0));
}

/** GPU bytes of one page (see the module comment for the formula). */
export function bytesPerPage(tileSize: number, layout: PageLayout = {}): number {
  const s = side(tileSize, layout.border ?? 0);
  return chainBytes(s) + (layout.colour ?? true ? chainBytes(s) : 0);
}

/** How many pages of `pageBytes` fit in `budgetMB` MiB. */
export function pagesInBudget(budgetMB: number, pageBytes: number): number {
  if (!(Number.isFinite(budgetMB) && budgetMB > 0)) throw new Error(`budget must be a positive number of MiB, got ${budgetMB}`);
  return Math.floor((budgetMB * MIB) / pageBytes);
}

/**
 * The layers a budget pays for: L page layers (heights + colour) and E refinement colour layers.
 * refine (the set's colour goes finer than its heights): L = ⌊budget / (bytesPerPage +
 * colourLayerBytes)⌋, E = L, both capped so that L + E ≤ maxLayers (the colour array holds
 * L + E layers: E = L = ⌊maxLayers / 2⌋ then); else E = 0, L = ⌊budget / bytesPerPage⌋ ≤
 * maxLayers. `cappedBy` names what held L below the budget's pages (null: the budget).
 */
export function pageLayers(
  budgetMB: number,
  tileSize: number,
  refine: boolean,
  maxLayers = Infinity,
  layout: PageLayout = {},
): { pages: number; extra: number; cappedBy: string | null } {
  const page = bytesPerPage(tileSize, layout);
  if (!refine) {
    const pages = pagesInBudget(budgetMB, page);
    return pages > maxLayers ? { pages: maxLayers, extra: 0, cappedBy: `MAX_ARRAY_TEXTURE_LAYERS ${maxLayers}` } : { pages, extra: 0, cappedBy: null };
  }
  const pages = pagesInBudget(budgetMB, page + colourLayerBytes(tileSize, layout));
  const cap = Math.floor(maxLayers / 2);
  return pages > cap ? { pages: cap, extra: cap, cappedBy: `MAX_ARRAY_TEXTURE_LAYERS ${maxLayers}` } : { pages, extra: pages, cappedBy: null };
}
