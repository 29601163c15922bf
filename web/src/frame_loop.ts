/**
 * The frame loop: frames are drawn on request at the next animation frame, not continuously.
 * Interactive frames on a slow GPU are drawn at a lower resolution (sized from the last
 * full-resolution frame's time to about 40 ms) and a full-resolution frame follows once input
 * pauses. A still full-resolution frame is then refined at the following animation frames
 * (hooks.refine: the anti-aliasing samples of gl/accumulate.ts) until the hook says it is done or
 * a change is drawn. Also what tests wait on: `whenIdle` resolves once nothing is pending,
 * `whenRefined` once the refinement is done too.
 */
import type { FrameInfo } from "./gl/renderer";

/** A full frame slower than this (ms) makes interactive frames coarser. */
const SLOW_FRAME_MS = 60;
/** The time (ms) a coarse interactive frame aims at. */
const TARGET_FRAME_MS = 40;
/** The full-resolution frame follows a coarse one after this pause in requests (ms). */
const REFINE_MS = 120;

export interface FrameHooks {
  /** Draw the scene at `scale` of the canvas's resolution; null when there is nothing to draw. */
  draw(scale: number): FrameInfo | null;
  /** A frame was drawn (the HUD, the readout follow it). */
  drawn(info: FrameInfo): void;
  /** Something outside the loop is still under way (a dataset loading): not idle. */
  busy(): boolean;
  /**
   * Progressive refinement of a still view (anti-aliasing samples, gl/accumulate.ts), asked at an
   * animation frame after a full-resolution frame while no other frame is due; true: ask again.
   */
  refine?(): boolean;
}

export class FrameLoop {
  /** Frames drawn since the page opened, and the last one's time (ms). */
  frames = 0;
  lastFrameMs = 0;
  /** True while the canvas shows a reduced-resolution frame that a full one will replace. */
  coarse = false;
  /** True when the view or settings changed since the last frame. */
  dirty = true;
  /** The last full-resolution frame's time (ms); 0 before the first. */
  fullFrameMs = 0;
  private nextScale = 1;
  private refineTimer = 0;
  private queued = false;
  private idleWaiters: (() => void)[] = [];
  /** A refinement step is queued for the next animation frame; waiters for the refinement's end. */
  private refineQueued = false;
  private refinedWaiters: (() => void)[] = [];

  constructor(private readonly hooks: FrameHooks) {}

  /**
   * Queue a frame; `quick`: an interactive one, coarse on a slow GPU (a full-resolution frame
   * follows once requests pause); else full resolution.
   */
  request(quick = true): void {
    this.dirty = true;
    if (quick && this.fullFrameMs > SLOW_FRAME_MS) this.nextScale = Math.max(0.25, Math.min(1, Math.sqrt(TARGET_FRAME_MS / this.fullFrameMs)));
    else if (!quick) this.nextScale = 1;
    window.clearTimeout(this.refineTimer);
    if (this.queued) return;
    this.queued = true;
    requestAnimationFrame(() => {
      this.queued = false;
      // a frame drawn since the request (now) already shows it: drawing again here at a
      // reduced scale would replace a full-resolution frame with a coarse one
      if (this.dirty) this.draw(this.nextScale);
      else {
        this.settle();
        // a refinement step skipped for this request (it saw it queued) starts again here
        if (!this.coarse) this.refineSoon();
      }
    });
  }

  /** Draw now at `scale` (not waiting for an animation frame) and yield once to the event loop. */
  now(scale = 1): Promise<void> {
    window.clearTimeout(this.refineTimer);
    this.draw(scale);
    return new Promise((r) => setTimeout(r, 0));
  }

  /** The scale of a dataset's first frame: a third (a ninth of the pixels) on a slow or unmeasured GPU. */
  firstFrameScale(): number {
    return this.fullFrameMs === 0 || this.fullFrameMs > SLOW_FRAME_MS ? 1 / 3 : 1;
  }

  /** Draw at `scale` at once (a coarse frame schedules its full-resolution successor). */
  draw(scale = 1): void {
    const info = this.hooks.draw(scale);
    if (!info) return;
    this.dirty = false;
    if (scale < 1) {
      this.coarse = true;
      this.nextScale = 1;
      this.refineTimer = window.setTimeout(() => this.request(false), REFINE_MS);
    } else {
      this.coarse = false;
      this.fullFrameMs = info.ms;
    }
    this.frames++;
    this.lastFrameMs = info.ms;
    this.hooks.drawn(info);
    this.settle();
    if (!this.coarse) this.refineSoon();
  }

  /** Queue a refinement step (hooks.refine) for the next animation frame; a frame due first restarts it. */
  private refineSoon(): void {
    if (!this.hooks.refine || this.refineQueued) return;
    this.refineQueued = true;
    requestAnimationFrame(() => {
      this.refineQueued = false;
      // a change (or a coarse frame's successor) is drawn first: its frame queues the next step
      if (!(this.queued || this.dirty || this.coarse) && this.hooks.refine!()) this.refineSoon();
      this.wakeRefined();
    });
  }

  /** Let the refinement's waiters look again (whenRefined loops until nothing is queued). */
  private wakeRefined(): void {
    const w = this.refinedWaiters;
    this.refinedWaiters = [];
    for (const f of w) f();
  }

  /** Resolves once idle and the still view's refinement (its anti-aliasing samples) is done. */
  async whenRefined(): Promise<void> {
    for (;;) {
      await this.whenIdle();
      if (!this.refineQueued) return;
      await new Promise<void>((r) => this.refinedWaiters.push(r));
    }
  }

  idle(): boolean {
    return !this.hooks.busy() && !this.queued && !this.coarse;
  }

  /** Resolve the waiters once idle (call after anything that may end a busy spell). */
  settle(): void {
    if (!this.idle()) return;
    const w = this.idleWaiters;
    this.idleWaiters = [];
    for (const f of w) f();
  }

  whenIdle(): Promise<void> {
    if (this.idle()) return Promise.resolve();
    return new Promise((r) => this.idleWaiters.push(r));
  }
}
