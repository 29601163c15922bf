/**
 * The URL hash kept in step with the page: written (replacing the history entry, debounced while
 * the view moves) from the state on screen, and read back when someone edits or pastes it.
 * The format is hash.ts's.
 */
import { formatHash, parseHash, type HashState } from "./hash";

/** Moves of the view write the hash this long after they stop (ms). */
const HASH_DELAY_MS = 150;

export interface HashHooks {
  /** The state to write: the dataset open, its view on the ground, the settings. */
  current(): HashState;
  /**
   * The hash was changed from outside (an edited or pasted link): apply `s`. True when it was
   * applied in place; false when it opens another dataset (which writes the hash itself).
   */
  changed(s: HashState): boolean;
}

export class HashSync {
  private written = "";
  private timer = 0;

  constructor(private readonly hooks: HashHooks) {}

  /** Follow edits of the hash from now on. */
  listen(): void {
    window.addEventListener("hashchange", () => this.onChange());
  }

  /** Write the hash now (a no-op when it already says this). */
  write(): void {
    window.clearTimeout(this.timer);
    const h = formatHash(this.hooks.current());
    if (h === this.written && location.hash === h) return;
    this.written = h;
    history.replaceState(null, "", h === "#" ? location.pathname + location.search : h);
  }

  /** Write the hash once the view has been still for a moment. */
  schedule(): void {
    window.clearTimeout(this.timer);
    this.timer = window.setTimeout(() => this.write(), HASH_DELAY_MS);
  }

  private onChange(): void {
    if (location.hash === this.written) return;
    if (this.hooks.changed(parseHash(location.hash))) this.written = location.hash;
  }
}
