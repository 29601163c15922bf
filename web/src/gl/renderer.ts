/**
 * All WebGL state lives here: the context, the stream programs (one per specialisation in use,
 * web/shaders/stream.fragment.glsl over the page arrays of gl/stream_pages.ts) and the draw of the
 * box, on the canvas or off screen.
 *
 * Texture units (web/shaders/README.md): 0 the page heights (R32F array, level 0 the samples in
 * frame units, levels 1.. each page's max chain), 1 the node table, 2 the page colours (RGBA8
 * array with mips: the pages' and the refinement tiles'), 3 the colour node table
 * (docs/imagery.md). Heightfield space: the streaming frame (max-zoom texels, x east, y north, z up);
 * heights become frame units through the height scale = exaggeration / ground metres per texel.
 */
import { mat4, vec3 } from "gl-matrix";
import { eyeOf, type ScreenShift, type ViewState } from "../camera";
import type { Settings } from "../settings";
import { linkProgram, type Program } from "./programs";
import { buildNodeTable, maxChain } from "../stream/node_table";
import { pyramidFromTileJson } from "../stream/quadtree";
import { StreamPages } from "./stream_pages";
import { splitParts } from "../split";
import { type Box, boxViewProjection, clearColour, drawBox, enumCode, SCENE, setUniforms, pixelSpread, streamBox, streamUniforms, type EffectInput, type ViewInput } from "./scene_params";

/** The sentinel the shaders take for a void sample (see _prelude.glsl). */
export const VOID_HEIGHT = -1.0e30;

/** WebGL2 or a needed extension is missing; the message says which, for the page to show. */
export class GLUnavailableError extends Error {
  constructor(message: string) {
    super(message);
    this.name = "GLUnavailableError";
  }
}

/**
 * A streamed tile set to draw (web/shaders/stream.fragment.glsl over the drawn cut of the page
 * arrays; the streaming frame of web/src/stream/quadtree.ts: max-zoom texels).
 */
export interface StreamFrame {
  pages: StreamPages;
  /** The frame's extent (the max-zoom window), frame units. */
  width: number;
  height: number;
  /** The set's height range, metres (bounds every page of every zoom). */
  min: number;
  max: number;
  /** Nodes in the table (the descent's step budget grows with it). */
  nodes: number;
  /** The colour array holds the pages' colours (tiles or a ramp); false: the shader's own ramp. */
  colour: boolean;
  /** A tileable set: the window repeats over the ray box (docs/streaming.md "Wrap"). */
  wrap: boolean;
}

export interface DrawParams {
  view: ViewState;
  /** The streamed set to draw (its drawn cut). */
  stream: StreamFrame;
  /** The settings, except that `pointLight` is in heightfield space (texels) here. */
  settings: Settings;
  /** Texels of height per metre (exaggeration / ground metres per texel). */
  heightScale: number;
  /** Where the target is drawn (camera.ts ScreenShift; default the canvas centre). */
  shift?: ScreenShift;
  /** The stream program's sub-pixel ray offset (pixels, scene_params aaJitter; accumulate.ts); default the pixel centre. */
  jitter?: [number, number];
}

export interface FrameInfo {
  /** Milliseconds from the draw call to the GPU having finished (a 1-pixel read-back syncs). */
  ms: number;
  width: number;
  height: number;
}

/**
 * The #defines that fix stream.fragment.glsl's mode, surface, wrap, shadows, water and debug
 * view at compile time (web/shaders/README.md, "Specialisation"; the same names and values as
 * server/headless/stream_render.py's render_cut sends). Software WebGL (SwiftShader) runs both sides of
 * every branch, so one program per combination in use draws much faster than one for all.
 */
export function specialisation(s: Settings, wrap: boolean): Record<string, string> {
  return {
    MODE: String(enumCode("mode", s.mode)),
    SURFACE: String(enumCode("surface", s.surface)),
    WRAP: wrap ? "true" : "false",
    SHADOWS: String(enumCode("shadows", s.shadows)),
    WATER: s.water ? "true" : "false",
    DEBUG_VIEW: String(enumCode("debug", s.debug)),
  };
}

export class Renderer {
  readonly gl: WebGL2RenderingContext;
  readonly maxTextureSize: number;
  /** Stream programs by their specialisation. */
  private streamPrograms = new Map<string, Program>();
  /** MAX_ARRAY_TEXTURE_LAYERS: the page arrays' most layers (WebGL2 guarantees 256). */
  readonly maxLayers: number;
  /** sky.fragment.glsl over the viewport (the atmosphere's sky behind the stream's box), linked on first use. */
  private sky: Program | null = null;
  private vao: WebGLVertexArrayObject;

  constructor(readonly canvas: HTMLCanvasElement) {
    const gl = canvas.getContext("webgl2", {
      antialias: false,
      preserveDrawingBuffer: true, // screenshots and test read-backs read the last frame
      premultipliedAlpha: false,
      depth: true,
    });
    if (!gl) {
      throw new GLUnavailableError(
        "This browser cannot create a WebGL2 context, which the viewer needs. Use a current Chrome, Chromium, Firefox or Safari with hardware acceleration (or WebGL) enabled.",
      );
    }
    if (!gl.getExtension("EXT_color_buffer_float")) {
      throw new GLUnavailableError(
        "WebGL2 is available but EXT_color_buffer_float is not: the viewer renders into and reads back float textures and cannot run here.",
      );
    }
    this.gl = gl;
    this.maxTextureSize = gl.getParameter(gl.MAX_TEXTURE_SIZE) as number;
    this.maxLayers = gl.getParameter(gl.MAX_ARRAY_TEXTURE_LAYERS) as number;
    this.vao = gl.createVertexArray()!;
  }

  /** The stream program specialised for these settings and wrap (linked on first use, kept). */
  streamProgram(s: Settings, wrap = false): Program {
    return this.specialised(this.streamPrograms, "stream.fragment.glsl", specialisation(s, wrap));
  }

  /** `fragment` over the box linked with `defines`, kept in `cache` by its defines. */
  private specialised(cache: Map<string, Program>, fragment: string, defines: Record<string, string>): Program {
    const key = JSON.stringify(defines);
    let prog = cache.get(key);
    if (!prog) {
      prog = linkProgram(this.gl, "box.vertex.glsl", fragment, defines);
      cache.set(key, prog);
    }
    return prog;
  }

  /**
   * Draw the stream program for `settings` once on a 2×2 page under a one-node table into a 1×1
   * viewport (and into the reduced-resolution buffer), without waiting: drivers such as
   * SwiftShader compile a pipeline at its first draw, which then overlaps the tile downloads
   * instead of delaying the first real frame. (Another combination of settings links its own
   * program at its first draw: 0.1–0.3 s on SwiftShader.)
   */
  warmUp(settings: Settings): void {
    const heights = new Float32Array([0, 1, 2, 3]);
    const view: ViewState = { target: [1, 1, 1], distance: 5, azimuth: -90, elevation: 45, fovy: 45, projection: "perspective" };
    const pages = new StreamPages(this.gl, 2, 1);
    try {
      pages.uploadHeights(0, heights, maxChain(heights, 2));
      const pyr = pyramidFromTileJson({ bounds: [-179, -80, 179, 80], minzoom: 0, maxzoom: 0, tileSize: 2 });
      pages.setTable(buildNodeTable(pyr, [{ z: 0, x: 0, y: 0, layer: 0 }], () => heights, settings.surface).data);
      const stream: StreamFrame = { pages, width: 2, height: 2, min: 0, max: 3, nodes: 1, colour: false, wrap: false };
      const p = { view, settings, heightScale: 1, stream };
      this.draw(p, { width: 1, height: 1, framebuffer: null }, false);
      // the reduced-resolution path renders into an RGBA8 renderbuffer: compile for it too
      this.drawScaled(p, 1 / Math.max(this.gl.drawingBufferWidth, this.gl.drawingBufferHeight), false);
    } finally {
      pages.dispose();
    }
  }

  /**
   * The box the rays are clipped to, frame units: the frame's extent in x/y, heights (and water)
   * in z, by web/shaders/scene.json's rule (gl/scene_params.ts, the headless host's too).
   */
  rayBox(p: DrawParams): Box {
    const s = p.heightScale;
    const water = { water: p.settings.water, waterLevel: p.settings.waterLevel * s };
    const st = p.stream;
    return streamBox({ width: st.width, height: st.height, zmin: st.min * s, zmax: st.max * s, tileSize: st.pages.tileSize, hasColour: st.colour, wrap: st.wrap }, water);
  }

  /** The effect settings the program takes (lengths in frame units). */
  private effectInput(p: DrawParams): EffectInput {
    const s = p.settings;
    const point = s.light === "point";
    return {
      mode: s.mode,
      surface: s.surface,
      shadows: s.shadows,
      debug: s.debug,
      light: s.light,
      lightVector: point ? (s.pointLight ?? this.defaultPointLight(p)) : Renderer.sunDirection(s.sunAzimuth, s.sunElevation),
      water: s.water,
      waterLevel: s.waterLevel * p.heightScale,
      atmosphere: s.atmosphere,
    };
  }

  /** Direction towards the sun, heightfield space: azimuth clockwise from north, elevation up. */
  static sunDirection(azimuthDeg: number, elevationDeg: number): [number, number, number] {
    const a = (azimuthDeg * Math.PI) / 180;
    const e = (elevationDeg * Math.PI) / 180;
    return [Math.sin(a) * Math.cos(e), Math.cos(a) * Math.cos(e), Math.sin(e)];
  }

  /** The point light's default place: above the box centre, half a map side over the top. */
  defaultPointLight(p: DrawParams): [number, number, number] {
    const b = this.rayBox(p);
    return [b.max[0] / 2, b.max[1] / 2, b.max[2] + SCENE.defaults.pointLightLift * Math.max(b.max[0], b.max[1])];
  }

  /**
   * Draw one frame into `target` (the canvas when null) of size w×h pixels.
   * Returns the frame time.
   */
  draw(p: DrawParams, size?: { width: number; height: number; framebuffer: WebGLFramebuffer | null }, sync = true): FrameInfo {
    const gl = this.gl;
    const width = size?.width ?? gl.drawingBufferWidth;
    const height = size?.height ?? gl.drawingBufferHeight;
    const start = performance.now();
    gl.bindFramebuffer(gl.FRAMEBUFFER, size?.framebuffer ?? null);
    gl.viewport(0, 0, width, height);
    gl.clearColor(...clearColour());
    gl.clearDepth(1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    if (p.stream) {
      this.drawSky(p, p.stream, width, height);
      // split view (split.ts): classic and the exact mode side by side, one scissored draw each
      for (const part of splitParts(p.settings, width, height)) {
        if (part.rect) {
          gl.enable(gl.SCISSOR_TEST);
          gl.scissor(...part.rect);
        }
        this.drawStream({ ...p, settings: part.settings }, p.stream, width, height);
      }
      gl.disable(gl.SCISSOR_TEST);
    }
    if (sync) {
      const px = new Uint8Array(4);
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px); // waits for the GPU
    }
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    return { ms: performance.now() - start, width, height };
  }

  /** The camera as the program takes it: the view-projection over the draw box of `p`'s ray box. */
  private viewInput(p: DrawParams, width: number, height: number): ViewInput {
    const vp = boxViewProjection(p.view, width / height, drawBox(this.rayBox(p)), p.shift);
    const eye = eyeOf(p.view);
    const dir = vec3.normalize(vec3.create(), vec3.subtract(vec3.create(), vec3.fromValues(...p.view.target), eye));
    return { eye, viewDir: dir, ortho: p.view.projection === "orthographic", viewProj: vp,
             invViewProj: mat4.invert(mat4.create(), vp)!, viewport: [width, height], jitter: p.jitter, pixelSpread: pixelSpread(p.view, height) };
  }

  /**
   * The atmosphere's sky (sky.fragment.glsl: sky() of _stream_sky.glsl, the glow and the sun's disc)
   * over the whole viewport before the stream's box, so that the pixels the box does not cover show
   * it too; nothing with the atmosphere off or in a debug view (the clear colour stays, as before).
   */
  private drawSky(p: DrawParams, st: StreamFrame, width: number, height: number): void {
    if (!p.settings.atmosphere || p.settings.debug !== "none") return;
    const gl = this.gl;
    this.sky ??= linkProgram(gl, "fullscreen.vertex.glsl", "sky.fragment.glsl");
    gl.useProgram(this.sky.program);
    gl.bindVertexArray(this.vao);
    gl.disable(gl.DEPTH_TEST);
    gl.disable(gl.CULL_FACE);
    const terrain = { width: st.width, height: st.height, zmin: st.min * p.heightScale, zmax: st.max * p.heightScale, tileSize: st.pages.tileSize, hasColour: st.colour, wrap: st.wrap,
      metresPerUnit: p.settings.exaggeration / p.heightScale, heightScale: p.heightScale };
    setUniforms(gl, this.sky.loc, streamUniforms(terrain, this.effectInput(p), this.viewInput(p, width, height)));
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }

  /** The stream program over `st`'s drawn cut (the caller has cleared and set the viewport). */
  private drawStream(p: DrawParams, st: StreamFrame, width: number, height: number): void {
    if (st.nodes === 0) return; // the view sees none of the set: the sky alone
    const gl = this.gl;
    const prog = this.streamProgram(p.settings, st.wrap);
    const u = prog.loc;
    gl.useProgram(prog.program);
    gl.bindVertexArray(this.vao);
    st.pages.bind();
    gl.uniform1i(u("uPages"), 0);
    gl.uniform1i(u("uNodes"), 1);
    gl.uniform1i(u("uPageColour"), 2);
    gl.uniform1i(u("uColourNodes"), 3);
    const terrain = { width: st.width, height: st.height, zmin: st.min * p.heightScale, zmax: st.max * p.heightScale, tileSize: st.pages.tileSize, hasColour: st.colour, wrap: st.wrap,
      metresPerUnit: p.settings.exaggeration / p.heightScale, heightScale: p.heightScale }; // heightScale = exaggeration / metres per texel
    // every value from web/shaders/scene.json's rules, as the headless host (stream_render) sets them
    setUniforms(gl, u, streamUniforms(terrain, this.effectInput(p), this.viewInput(p, width, height)));
    if (SCENE.raster.streamDepthTest) gl.enable(gl.DEPTH_TEST);
    else gl.disable(gl.DEPTH_TEST);
    // back faces only: they cover the box's silhouette from outside and surround the eye inside
    gl.enable(gl.CULL_FACE);
    gl.cullFace(gl[SCENE.raster.cullFace as "FRONT"]);
    gl.drawArrays(gl.TRIANGLES, 0, 36);
  }

  private low: (Target & { w: number; h: number }) | null = null;

  /**
   * Draw at `scale` of the canvas resolution into an off-screen buffer and stretch it onto the
   * canvas: a quick frame (first frame, dragging) on a slow GPU. Scale 1 draws directly.
   */
  drawScaled(p: DrawParams, scale: number, sync = true): FrameInfo {
    const gl = this.gl;
    const W = gl.drawingBufferWidth;
    const H = gl.drawingBufferHeight;
    const w = Math.max(1, Math.round(W * scale));
    const h = Math.max(1, Math.round(H * scale));
    if (scale >= 1 || (w === W && h === H)) return this.draw(p);
    const start = performance.now();
    if (!this.low || this.low.w !== w || this.low.h !== h) {
      if (this.low) deleteTarget(gl, this.low);
      this.low = { ...createTarget(gl, w, h), w, h };
    }
    this.draw(p, { width: w, height: h, framebuffer: this.low.fb }, false);
    gl.bindFramebuffer(gl.READ_FRAMEBUFFER, this.low.fb);
    gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, null);
    gl.blitFramebuffer(0, 0, w, h, 0, 0, W, H, gl.COLOR_BUFFER_BIT, gl.LINEAR);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    if (sync) {
      const px = new Uint8Array(4);
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px); // waits for the GPU
    }
    return { ms: performance.now() - start, width: w, height: h };
  }

  /** The canvas pixels, RGBA, rows top-down (as an image). */
  readPixels(): { width: number; height: number; data: Uint8Array } {
    const gl = this.gl;
    const w = gl.drawingBufferWidth;
    const h = gl.drawingBufferHeight;
    return { width: w, height: h, data: flipRows(readRgba(gl, w, h), w, h) };
  }

  /** Render at a chosen size off screen and return the RGBA pixels, rows top-down. */
  renderOffscreen(p: DrawParams, width: number, height: number): Uint8Array {
    const gl = this.gl;
    const target = createTarget(gl, width, height);
    try {
      this.draw(p, { width, height, framebuffer: target.fb });
      gl.bindFramebuffer(gl.FRAMEBUFFER, target.fb);
      return flipRows(readRgba(gl, width, height), width, height);
    } finally {
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      deleteTarget(gl, target);
    }
  }
}

interface Target {
  fb: WebGLFramebuffer;
  colour: WebGLRenderbuffer;
  depth: WebGLRenderbuffer;
}

/** An off-screen RGBA8 + 24-bit depth framebuffer of w×h pixels (left unbound). */
function createTarget(gl: WebGL2RenderingContext, w: number, h: number): Target {
  const fb = gl.createFramebuffer()!;
  const colour = gl.createRenderbuffer()!;
  const depth = gl.createRenderbuffer()!;
  gl.bindRenderbuffer(gl.RENDERBUFFER, colour);
  gl.renderbufferStorage(gl.RENDERBUFFER, gl.RGBA8, w, h);
  gl.bindRenderbuffer(gl.RENDERBUFFER, depth);
  gl.renderbufferStorage(gl.RENDERBUFFER, gl.DEPTH_COMPONENT24, w, h);
  gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
  gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.RENDERBUFFER, colour);
  gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, depth);
  gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  return { fb, colour, depth };
}

function deleteTarget(gl: WebGL2RenderingContext, t: Target): void {
  gl.deleteFramebuffer(t.fb);
  gl.deleteRenderbuffer(t.colour);
  gl.deleteRenderbuffer(t.depth);
}

function readRgba(gl: WebGL2RenderingContext, w: number, h: number): Uint8Array {
  const data = new Uint8Array(w * h * 4);
  gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, data);
  return data;
}

function flipRows(data: Uint8Array, w: number, h: number): Uint8Array {
  const out = new Uint8Array(data.length);
  const row = w * 4;
  for (let y = 0; y < h; y++) out.set(data.subarray((h - 1 - y) * row, (h - y) * row), y * row);
  return out;
}
