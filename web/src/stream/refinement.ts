/**
 * The refinement colour layers' bookkeeping (docs/imagery.md; pure: no GL, no fetch): which
 * refinement colour tiles ("z/x/y", zooms above the heights' max) sit in which of the E extra colour
 * layers, which are requested, and which to evict. streaming.ts drives it: `select` after each
 * residency update (the tiles refineColour chose, in its order), `fill` before fetching (queues the
 * wanted tiles neither resident, pending nor failed, each with a layer reserved), `take` the
 * requests, `landed` / `failed` as they come back.
 *
 * - A layer is reserved at queue time, so resident + pending never exceed E.
 * - No layer free: the least recently wanted resident tile that the selection does not want now is
 *   evicted (ties: the one that became resident first); none: the rest wait (a tile in flight that
 *   is no longer wanted holds its layer until it lands, then is the first evictable).
 * - A new selection forgets queued requests it no longer wants (their layers go back); the ones in
 *   flight land as resident (a cache for the next view).
 * - A failed tile is not asked again (the page's own colour shows there).
 * - `drawn()`: the wanted resident tiles in the selection's order: what the colour table holds.
 */
export class RefinementLayers {
  private readonly free: number[];
  private readonly resident = new Map<string, { layer: number; used: number }>();
  private readonly pending = new Map<string, number>(); // key -> reserved layer (queued or in flight)
  private readonly failedKeys = new Set<string>();
  private queue: string[] = [];
  private wanted: string[] = [];
  private wantedSet = new Set<string>();
  private stamp = 0;

  /** layers: the extra colour layers' indices (E of them). */
  constructor(layers: readonly number[]) {
    this.free = [...layers].reverse(); // pop() gives the first
  }

  get capacity(): number {
    return this.free.length + this.resident.size + this.pending.size;
  }

  /** A new selection (refinement keys in the selection's order, at most `capacity`). */
  select(keys: readonly string[]): void {
    if (keys.length > this.capacity) throw new Error(`${keys.length} refinement tiles selected, the layers hold ${this.capacity}`);
    const stamp = ++this.stamp;
    this.wanted = [...keys];
    this.wantedSet = new Set(keys);
    for (const k of this.queue)
      if (!this.wantedSet.has(k)) {
        this.free.push(this.pending.get(k)!);
        this.pending.delete(k);
      }
    this.queue = this.queue.filter((k) => this.wantedSet.has(k));
    for (const k of keys) {
      const r = this.resident.get(k);
      if (r) r.used = stamp;
    }
    this.fill();
  }

  /** Queue the wanted tiles neither resident, pending nor failed, in order, each with a layer reserved. */
  fill(): void {
    for (const k of this.wanted) {
      if (this.resident.has(k) || this.pending.has(k) || this.failedKeys.has(k)) continue;
      const layer = this.layer();
      if (layer === undefined) return; // in-flight tiles no longer wanted hold the rest, for now
      this.pending.set(k, layer);
      this.queue.push(k);
    }
  }

  private layer(): number | undefined {
    const free = this.free.pop();
    if (free !== undefined) return free;
    let victim: string | null = null;
    let oldest = Infinity;
    for (const [k, r] of this.resident)
      if (!this.wantedSet.has(k) && r.used < oldest) [victim, oldest] = [k, r.used];
    if (victim === null) return undefined;
    const layer = this.resident.get(victim)!.layer;
    this.resident.delete(victim);
    return layer;
  }

  /** Up to `n` queued requests, in order (they are in flight from now on). */
  take(n: number): string[] {
    return this.queue.splice(0, Math.max(0, n));
  }

  /** Requests queued, not yet taken. */
  get queued(): number {
    return this.queue.length;
  }

  /** A requested tile arrived: the layer to upload it into (it is resident from now on); undefined: forgotten meanwhile. */
  landed(key: string): number | undefined {
    const layer = this.pending.get(key);
    if (layer === undefined) return undefined;
    this.pending.delete(key);
    this.queue = this.queue.filter((k) => k !== key);
    this.resident.set(key, { layer, used: this.wantedSet.has(key) ? this.stamp : 0 });
    return layer;
  }

  /** A requested tile failed: its layer goes back and it is not asked again. */
  failed(key: string): void {
    this.failedKeys.add(key);
    const layer = this.pending.get(key);
    if (layer !== undefined) this.free.push(layer);
    this.pending.delete(key);
    this.queue = this.queue.filter((k) => k !== key);
  }

  /** The wanted resident tiles and their layers, in the selection's order. */
  drawn(): [string, number][] {
    return this.wanted.filter((k) => this.resident.has(k)).map((k) => [k, this.resident.get(k)!.layer]);
  }

  get wantedCount(): number {
    return this.wanted.length;
  }
  get residentCount(): number {
    return this.resident.size;
  }
  get pendingCount(): number {
    return this.pending.size;
  }
  get failedCount(): number {
    return this.failedKeys.size;
  }
  isFailed(key: string): boolean {
    return this.failedKeys.has(key);
  }
}
