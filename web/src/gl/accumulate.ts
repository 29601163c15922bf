/**
 * Progressive anti-aliasing (issue 15 item 4). While the view stays still the frame loop asks for
 * refinement steps: each draws a few more samples of the streamed view whose primary rays leave
 * the pixel at the sub-pixel offsets aaJitter(k) (scene_params.ts: R2, sample 0 the centre; the
 * headless --samples uses the same sequence, server/headless/accumulate.py), folds each into a
 * running mean in a float texture (web/shaders/accumulate.fragment.glsl: mean += (sample − mean) /
 * (k + 1), ping-pong between two textures) and shows the mean on the canvas. Any change draws a
 * plain frame (sample 0, straight to the canvas, as without anti-aliasing: a moving camera costs
 * nothing and lags nothing), which restarts the count.
 *
 * Targets, at the drawing buffer's size: the sample (RGBA8 + 24-bit depth; each sample is
 * quantised as the canvas would be, as the headless host quantises its samples) and two means
 * (RGBA32F, else RGBA16F: EXT_color_buffer_float, which the renderer already requires, makes both
 * renderable; no float blending is needed). Where neither is renderable accumulation is off and
 * `unavailable` says why (the viewer draws one sample a pixel, as before).
 */
import { linkProgram, type Program } from "./programs";
import type { DrawParams, Renderer } from "./renderer";
import { aaJitter } from "./scene_params";

/** Samples a still view accumulates by default (the panel's "anti-aliasing samples"; 1 = off). */
export const DEFAULT_SAMPLES = 16;
/** The most samples the panel, `?samples=` and screenshots take. */
export const MAX_SAMPLES = 64;
/** Milliseconds of samples one refinement step draws (at least one sample; GPU-synced). */
export const STEP_MS = 12;

/**
 * The page's starting sample count: `?samples=N` (1..MAX_SAMPLES); without it DEFAULT_SAMPLES,
 * except on a page with the test hook (`?testhook=1`), whose pixel tests were written for one
 * sample a pixel: there 1 (a test turns accumulation on with `?samples=N` or the hook's setSamples).
 * `error`: the one line a refused value gives (the default then applies).
 */
export function samplesFromQuery(search: string): { samples: number; error: string | null } {
  const q = new URLSearchParams(search);
  const fallback = q.get("testhook") === "1" ? 1 : DEFAULT_SAMPLES;
  const raw = q.get("samples");
  if (raw === null) return { samples: fallback, error: null };
  const n = Number(raw);
  if (!Number.isInteger(n) || n < 1 || n > MAX_SAMPLES)
    return { samples: fallback, error: `?samples= must be an integer from 1 to ${MAX_SAMPLES}, got ${JSON.stringify(raw)}` };
  return { samples: n, error: null };
}

/** One set of accumulation targets of w×h pixels. */
interface Targets {
  w: number;
  h: number;
  sample: WebGLTexture;
  depth: WebGLRenderbuffer;
  sampleFb: WebGLFramebuffer;
  mean: [WebGLTexture, WebGLTexture];
  meanFb: [WebGLFramebuffer, WebGLFramebuffer];
  /** The mean holding samples 0..count−1. */
  cur: 0 | 1;
}

export class Accumulator {
  /** Samples in the picture on the canvas: 1 after a plain frame, 0 after a coarse one (not refined). */
  count = 0;
  /** Why accumulation is off here (no renderable float format); null while it works. */
  unavailable: string | null = null;
  /** The means' format: "RGBA32F" or "RGBA16F" (null before the first refinement). */
  format: "RGBA32F" | "RGBA16F" | null = null;
  private prog: Program | null = null;
  private vao: WebGLVertexArrayObject | null = null;
  private canvasTargets: Targets | null = null;
  /** The canvas's sample 0 is not yet in the mean. */
  private seeded = false;

  constructor(private readonly r: Renderer) {}

  /** A plain frame is on the canvas (sample 0 of a new picture); `full`: at the canvas's resolution (else not refined). */
  restart(full: boolean): void {
    this.count = full ? 1 : 0;
    this.seeded = false;
  }

  /** More samples wanted for at most `max` (a plain full-resolution frame of a streamed view is up and accumulation works here). */
  wants(p: DrawParams, max: number): boolean {
    return this.unavailable === null && p.stream != null && this.count >= 1 && this.count < Math.min(max, MAX_SAMPLES);
  }

  /**
   * One refinement step: draw samples count, count+1, ... of `p` until `max` or STEP_MS have
   * passed (at least one), fold them into the mean and show it on the canvas. Returns whether
   * more samples are wanted. `p` must be what drew the plain frame (the caller restarts on change).
   */
  refine(p: DrawParams, max: number, stepMs = STEP_MS): boolean {
    if (!this.wants(p, max)) return false;
    const gl = this.r.gl;
    const W = gl.drawingBufferWidth;
    const H = gl.drawingBufferHeight;
    const t = this.targetsFor(W, H);
    if (!t) return false;
    if (!this.seeded) {
      // sample 0 is the canvas: copy it into the sample texture and make it the mean
      gl.disable(gl.SCISSOR_TEST); // (the blit obeys it)
      gl.bindFramebuffer(gl.READ_FRAMEBUFFER, null);
      gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, t.sampleFb);
      gl.blitFramebuffer(0, 0, W, H, 0, 0, W, H, gl.COLOR_BUFFER_BIT, gl.NEAREST);
      this.fold(t, 1);
      this.seeded = true;
    }
    const n = Math.min(max, MAX_SAMPLES);
    const start = performance.now();
    do {
      this.r.draw({ ...p, jitter: aaJitter(this.count) }, { width: W, height: H, framebuffer: t.sampleFb }, true);
      this.fold(t, 1 / (this.count + 1));
      this.count++;
    } while (this.count < n && performance.now() - start < stepMs);
    this.show(t, null);
    return this.count < n;
  }

  /**
   * `p` drawn off screen at w×h with `samples` samples (the mean, rounded to RGBA8), rows
   * top-down: a screenshot at a chosen size. Null where accumulation is unavailable (the caller
   * draws one sample).
   */
  renderOffscreen(p: DrawParams, w: number, h: number, samples: number): Uint8Array | null {
    if (this.unavailable !== null) return null;
    const t = this.createTargets(w, h);
    if (!t) return null;
    const gl = this.r.gl;
    try {
      const n = Math.max(1, Math.min(samples, MAX_SAMPLES));
      for (let k = 0; k < n; k++) {
        this.r.draw({ ...p, jitter: aaJitter(k) }, { width: w, height: h, framebuffer: t.sampleFb }, false);
        this.fold(t, 1 / (k + 1));
      }
      this.show(t, t.sampleFb); // the mean, rounded, back into the RGBA8 sample texture
      gl.bindFramebuffer(gl.FRAMEBUFFER, t.sampleFb);
      const data = new Uint8Array(w * h * 4);
      gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, data);
      const out = new Uint8Array(data.length);
      const row = w * 4;
      for (let y = 0; y < h; y++) out.set(data.subarray((h - 1 - y) * row, (h - y) * row), y * row);
      return out;
    } finally {
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      this.deleteTargets(t);
    }
  }

  /** Free the canvas's targets (they are made again at the next refinement). */
  dispose(): void {
    if (this.canvasTargets) this.deleteTargets(this.canvasTargets);
    this.canvasTargets = null;
  }

  private targetsFor(w: number, h: number): Targets | null {
    const c = this.canvasTargets;
    if (c && c.w === w && c.h === h) return c;
    this.dispose();
    this.canvasTargets = this.createTargets(w, h);
    return this.canvasTargets;
  }

  /** Mean := mix(mean, sample, weight) into the other mean texture, which becomes the current one. */
  private fold(t: Targets, weight: number): void {
    this.pass(t.meanFb[1 - t.cur], t.w, t.h, t.mean[t.cur], t.sample, weight);
    t.cur = (1 - t.cur) as 0 | 1;
  }

  /** The current mean into `fb` (null: the canvas), rounded to its format. */
  private show(t: Targets, fb: WebGLFramebuffer | null): void {
    this.pass(fb, t.w, t.h, t.mean[t.cur], t.mean[t.cur], 0);
  }

  private pass(fb: WebGLFramebuffer | null, w: number, h: number, mean: WebGLTexture, sample: WebGLTexture, weight: number): void {
    const gl = this.r.gl;
    this.prog ??= linkProgram(gl, "fullscreen.vertex.glsl", "accumulate.fragment.glsl");
    this.vao ??= gl.createVertexArray()!;
    const u = this.prog.loc;
    gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
    gl.viewport(0, 0, w, h);
    gl.disable(gl.DEPTH_TEST);
    gl.disable(gl.CULL_FACE);
    gl.disable(gl.BLEND);
    gl.disable(gl.SCISSOR_TEST);
    gl.useProgram(this.prog.program);
    gl.bindVertexArray(this.vao);
    gl.activeTexture(gl.TEXTURE1);
    gl.bindTexture(gl.TEXTURE_2D, sample);
    gl.activeTexture(gl.TEXTURE0);
    gl.bindTexture(gl.TEXTURE_2D, mean);
    gl.uniform1i(u("uMean"), 0);
    gl.uniform1i(u("uSample"), 1);
    gl.uniform1f(u("uWeight"), weight);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  }

  private texture(w: number, h: number, format: number): WebGLTexture {
    const gl = this.r.gl;
    const tex = gl.createTexture()!;
    gl.bindTexture(gl.TEXTURE_2D, tex);
    gl.texStorage2D(gl.TEXTURE_2D, 1, format, w, h);
    for (const [k, v] of [[gl.TEXTURE_MIN_FILTER, gl.NEAREST], [gl.TEXTURE_MAG_FILTER, gl.NEAREST], [gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE], [gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE]])
      gl.texParameteri(gl.TEXTURE_2D, k, v);
    return tex;
  }

  private framebuffer(tex: WebGLTexture, depth: WebGLRenderbuffer | null): WebGLFramebuffer {
    const gl = this.r.gl;
    const fb = gl.createFramebuffer()!;
    gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, tex, 0);
    if (depth) gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, depth);
    return fb;
  }

  /** Sample and mean targets of w×h (the first float format that is renderable); null (and `unavailable` set) when none is. */
  private createTargets(w: number, h: number): Targets | null {
    const gl = this.r.gl;
    const sample = this.texture(w, h, gl.RGBA8);
    const depth = gl.createRenderbuffer()!;
    gl.bindRenderbuffer(gl.RENDERBUFFER, depth);
    gl.renderbufferStorage(gl.RENDERBUFFER, gl.DEPTH_COMPONENT24, w, h);
    const sampleFb = this.framebuffer(sample, depth);
    for (const name of ["RGBA32F", "RGBA16F"] as const) {
      const mean: [WebGLTexture, WebGLTexture] = [this.texture(w, h, gl[name]), this.texture(w, h, gl[name])];
      const meanFb: [WebGLFramebuffer, WebGLFramebuffer] = [this.framebuffer(mean[0], null), this.framebuffer(mean[1], null)];
      const ok = meanFb.every((fb) => {
        gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
        return gl.checkFramebufferStatus(gl.FRAMEBUFFER) === gl.FRAMEBUFFER_COMPLETE;
      });
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      if (ok) {
        this.format = name;
        gl.activeTexture(gl.TEXTURE0);
        return { w, h, sample, depth, sampleFb, mean, meanFb, cur: 0 };
      }
      meanFb.forEach((fb) => gl.deleteFramebuffer(fb));
      mean.forEach((tex) => gl.deleteTexture(tex));
    }
    gl.deleteFramebuffer(sampleFb);
    gl.deleteRenderbuffer(depth);
    gl.deleteTexture(sample);
    this.unavailable = "anti-aliasing is off: this GPU renders to neither RGBA32F nor RGBA16F textures (one sample a pixel)";
    console.warn(`heightcast: ${this.unavailable}`);
    return null;
  }

  private deleteTargets(t: Targets): void {
    const gl = this.r.gl;
    for (const fb of [t.sampleFb, ...t.meanFb]) gl.deleteFramebuffer(fb);
    for (const tex of [t.sample, ...t.mean]) gl.deleteTexture(tex);
    gl.deleteRenderbuffer(t.depth);
  }
}
