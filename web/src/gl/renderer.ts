/**
 * All WebGL state lives here: the context, the programs (the reduction, and one raycast program
 * per specialisation in use), the height and colour textures, the reduction pass that builds the
 * height texture's max mips, and the draw of the box.
 *
 * Texture units (web/shaders/README.md): 0 heights (one R32F texture, power-of-two padded: level 0
 * the samples in metres, VOID_HEIGHT for holes, levels 1..L their max mips), 2 colour (RGBA8 W×H).
 * Heightfield space: texels, x = column, y = row from the south, z up; heights become texels
 * through uHeightScale = exaggeration / ground metres per texel.
 */
import { mat4, vec3 } from "gl-matrix";
import { eyeOf, type ScreenShift, type ViewState } from "../camera";
import type { Settings, Surface } from "../settings";
import { linkProgram, type Program } from "./programs";
import { buildNodeTable, maxChain } from "../stream/node_table";
import { pyramidFromTileJson } from "../stream/quadtree";
import { StreamPages } from "./stream_pages";
import { splitParts } from "../split";
import { type Box, boxViewProjection, clearColour, drawBox, enumCode, raycastBox, raycastUniforms, SCENE, setUniforms, streamBox, streamUniforms, type EffectInput, type ViewInput } from "./scene_params";

/** The sentinel the shaders take for a void sample (see _prelude.glsl). */
export const VOID_HEIGHT = -1.0e30;

/** WebGL2 or a needed extension is missing; the message says which, for the page to show. */
export class GLUnavailableError extends Error {
  constructor(message: string) {
    super(message);
    this.name = "GLUnavailableError";
  }
}

export interface TerrainData {
  /** Samples per row and rows. */
  width: number;
  height: number;
  /** Metres, row 0 = south, NaN = void. */
  heights: Float32Array;
  /** RGBA8, same layout; null = the shader's own elevation ramp. */
  colour: Uint8Array | null;
  /** Tileable map: texel coordinates wrap. */
  wrap: boolean;
  /** min / max finite height, metres. */
  min: number;
  max: number;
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
}

export interface DrawParams {
  view: ViewState;
  /** Draw this streamed set (else the single terrain texture of setTerrain). */
  stream?: StreamFrame | null;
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

function nextPow2(n: number): number {
  let p = 1;
  while (p < n) p *= 2;
  return p;
}

/** Leaf cells of a map per surface model (shader's uCells). */
export function leafCells(width: number, height: number, surface: Surface, wrap: boolean): [number, number] {
  if (surface === "voxel" || wrap) return [width, height];
  return [Math.max(1, width - 1), Math.max(1, height - 1)];
}

/**
 * The #defines that fix raycast.fragment.glsl's mode, surface, wrap, shadows, water and debug
 * view at compile time (web/shaders/README.md, "Specialisation"; the same names and values as
 * server/headless/scene.py's specialisation()). Software WebGL (SwiftShader) runs both sides of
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
  /** Raycast programs by their specialisation (linked on first use, kept). */
  private raycastPrograms = new Map<string, Program>();
  /** Stream programs by their specialisation. */
  private streamPrograms = new Map<string, Program>();
  /** MAX_ARRAY_TEXTURE_LAYERS: the page arrays' most layers (WebGL2 guarantees 256). */
  readonly maxLayers: number;
  private reduce: Program;
  /** sky.fragment.glsl over the viewport (the atmosphere's sky behind the stream's box), linked on first use. */
  private sky: Program | null = null;
  private vao: WebGLVertexArrayObject;
  private heightsTex: WebGLTexture | null = null;
  private colourTex: WebGLTexture | null = null;
  private chainSize: [number, number] = [1, 1];
  private chainLevels = 0;
  private chainSurface: Surface | null = null;
  private fbo: WebGLFramebuffer;
  terrain: TerrainData | null = null;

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
        "WebGL2 is available but EXT_color_buffer_float is not: the viewer renders its max-mip chain into float textures and cannot run here.",
      );
    }
    this.gl = gl;
    this.maxTextureSize = gl.getParameter(gl.MAX_TEXTURE_SIZE) as number;
    this.maxLayers = gl.getParameter(gl.MAX_ARRAY_TEXTURE_LAYERS) as number;
    this.reduce = linkProgram(gl, "fullscreen.vertex.glsl", "maxmip_reduce.fragment.glsl");
    this.vao = gl.createVertexArray()!;
    this.fbo = gl.createFramebuffer()!;
  }

  /** The raycast program specialised for these settings and terrain (linked on first use). */
  raycastProgram(s: Settings, wrap: boolean): Program {
    return this.specialised(this.raycastPrograms, "raycast.fragment.glsl", specialisation(s, wrap));
  }

  /** The stream program specialised for these settings (linked on first use, kept). */
  streamProgram(s: Settings): Program {
    return this.specialised(this.streamPrograms, "stream.fragment.glsl", specialisation(s, false));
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
   * Draw the reduction, the raycast program and the stream program for `settings` once on a 2×2
   * terrain into a 1×1 viewport, without waiting: drivers such as SwiftShader compile a pipeline at its first draw,
   * which then overlaps the tile downloads instead of delaying the first real frame. (Another
   * combination of settings links its own program at its first draw: 0.1–0.3 s on SwiftShader.)
   */
  warmUp(settings: Settings): void {
    const heights = new Float32Array([0, 1, 2, 3]);
    this.setTerrain({ width: 2, height: 2, heights, colour: null, wrap: false, min: 0, max: 3 }, settings.surface);
    const view: ViewState = { target: [1, 1, 1], distance: 5, azimuth: -90, elevation: 45, fovy: 45, projection: "perspective" };
    const p = { view, settings, heightScale: 1 };
    this.draw(p, { width: 1, height: 1, framebuffer: null }, false);
    // the reduced-resolution path renders into an RGBA8 renderbuffer: compile for it too
    this.drawScaled(p, 1 / Math.max(this.gl.drawingBufferWidth, this.gl.drawingBufferHeight), false);
    this.terrain = null;
    // the stream program too: one 2×2 page under a one-node table
    const pages = new StreamPages(this.gl, 2, 1);
    try {
      pages.uploadHeights(0, heights, maxChain(heights, 2));
      const pyr = pyramidFromTileJson({ bounds: [-179, -80, 179, 80], minzoom: 0, maxzoom: 0, tileSize: 2 });
      pages.setTable(buildNodeTable(pyr, [{ z: 0, x: 0, y: 0, layer: 0 }], () => heights, settings.surface).data);
      const stream: StreamFrame = { pages, width: 2, height: 2, min: 0, max: 3, nodes: 1, colour: false };
      this.draw({ ...p, stream }, { width: 1, height: 1, framebuffer: null }, false);
      this.drawScaled({ ...p, stream }, 1 / Math.max(this.gl.drawingBufferWidth, this.gl.drawingBufferHeight), false);
    } finally {
      pages.dispose();
    }
  }

  /** Upload a terrain (replacing the last) and build its max mips for `surface`. */
  setTerrain(t: TerrainData, surface: Surface): void {
    const gl = this.gl;
    if (t.width > this.maxTextureSize || t.height > this.maxTextureSize) {
      throw new Error(`terrain ${t.width}×${t.height} exceeds MAX_TEXTURE_SIZE ${this.maxTextureSize}`);
    }
    for (const tex of [this.heightsTex, this.colourTex]) if (tex) gl.deleteTexture(tex);
    // one R32F texture: level 0 the samples (power-of-two padded), levels 1..L their max mips
    const w = nextPow2(t.width);
    const h = nextPow2(t.height);
    const levels = Math.log2(Math.max(w, h));
    this.heightsTex = gl.createTexture()!;
    gl.bindTexture(gl.TEXTURE_2D, this.heightsTex);
    gl.texStorage2D(gl.TEXTURE_2D, levels + 1, gl.R32F, w, h);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST_MIPMAP_NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    this.chainSize = [w, h];
    this.chainLevels = levels;
    // the power-of-two padding is void, as in the headless renderer (new storage is zeros)
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.fbo);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, this.heightsTex, 0);
    gl.clearBufferfv(gl.COLOR, 0, [VOID_HEIGHT, 0, 0, 0]);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, null, 0);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
    // NaN → VOID_HEIGHT in strips, so a big map needs no second full-size copy
    const rows = Math.max(1, Math.floor((1 << 20) / t.width));
    const strip = new Float32Array(rows * t.width);
    for (let y0 = 0; y0 < t.height; y0 += rows) {
      const n = Math.min(rows, t.height - y0);
      const src = t.heights.subarray(y0 * t.width, (y0 + n) * t.width);
      for (let i = 0; i < src.length; i++) strip[i] = Number.isNaN(src[i]) ? VOID_HEIGHT : src[i];
      gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, y0, t.width, n, gl.RED, gl.FLOAT, strip, 0);
    }
    this.colourTex = gl.createTexture()!;
    gl.bindTexture(gl.TEXTURE_2D, this.colourTex);
    gl.texStorage2D(gl.TEXTURE_2D, 1, gl.RGBA8, t.width, t.height);
    this.setNearest();
    if (t.colour) gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, t.width, t.height, gl.RGBA, gl.UNSIGNED_BYTE, t.colour);
    this.terrain = t;
    this.chainSurface = null;
    this.buildMaxMips(surface);
  }

  /** Replace the colour texture's contents (a client-side ramp), or drop back to the shader ramp. */
  setColour(colour: Uint8Array | null): void {
    const t = this.terrain;
    if (!t || !this.colourTex) return;
    t.colour = colour;
    if (!colour) return;
    const gl = this.gl;
    gl.bindTexture(gl.TEXTURE_2D, this.colourTex);
    gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, t.width, t.height, gl.RGBA, gl.UNSIGNED_BYTE, colour);
  }

  private setNearest(): void {
    const gl = this.gl;
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
  }

  /**
   * The height texture's max mips through maxmip_reduce.fragment.glsl, levels 1..L: level 1 the
   * max of 2×2 leaf cells (per surface model: a voxel's sample, a bilinear cell's four corners),
   * each level above the max of its 2×2 children. While level k−1 is read its BASE = MAX level
   * is k−1, so texelFetch's lod (relative to the base level) is 0. Level 0, the samples, stays.
   */
  buildMaxMips(surface: Surface): void {
    const t = this.terrain;
    const tex = this.heightsTex;
    if (!t || !tex || this.chainSurface === surface) return;
    const gl = this.gl;
    const [cx, cy] = leafCells(t.width, t.height, surface, t.wrap);
    const [w, h] = this.chainSize;
    const levels = this.chainLevels;
    const p = this.reduce;
    gl.useProgram(p.program);
    gl.bindVertexArray(this.vao);
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.fbo);
    gl.disable(gl.DEPTH_TEST);
    gl.disable(gl.CULL_FACE);
    gl.disable(gl.BLEND);
    gl.uniform1i(p.loc("uSource"), 0);
    gl.uniform2i(p.loc("uCells"), cx, cy);
    gl.uniform1i(p.loc("uWrap"), t.wrap ? 1 : 0);
    gl.activeTexture(gl.TEXTURE0);
    gl.bindTexture(gl.TEXTURE_2D, tex);
    try {
      for (let k = 1; k <= levels; k++) {
        gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, tex, k);
        const status = gl.checkFramebufferStatus(gl.FRAMEBUFFER);
        if (status !== gl.FRAMEBUFFER_COMPLETE) throw new Error(`max-mip level ${k} framebuffer incomplete (0x${status.toString(16)})`);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_BASE_LEVEL, k - 1);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAX_LEVEL, k - 1);
        if (k === 1) {
          gl.uniform1i(p.loc("uReduceMode"), enumCode("surface", surface));
          gl.uniform2i(p.loc("uSourceSize"), t.width, t.height);
        } else {
          gl.uniform1i(p.loc("uReduceMode"), 2);
          gl.uniform2i(p.loc("uSourceSize"), Math.max(1, w >> (k - 1)), Math.max(1, h >> (k - 1)));
        }
        gl.viewport(0, 0, Math.max(1, w >> k), Math.max(1, h >> k));
        gl.drawArrays(gl.TRIANGLES, 0, 3);
      }
      this.chainSurface = surface;
    } finally {
      // the samples stay readable at level 0 whatever happened above
      gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, null, 0);
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      gl.bindTexture(gl.TEXTURE_2D, tex);
      gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_BASE_LEVEL, 0);
      gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAX_LEVEL, levels);
    }
  }

  /** Read back one level of the height texture (0: the samples; R32F values, texture units = metres). */
  readChainLevel(level: number): { width: number; height: number; data: Float32Array } {
    const gl = this.gl;
    const w = Math.max(1, this.chainSize[0] >> level);
    const h = Math.max(1, this.chainSize[1] >> level);
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.fbo);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, this.heightsTex, level);
    const rgba = new Float32Array(w * h * 4);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.FLOAT, rgba);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, null, 0);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    const data = new Float32Array(w * h);
    for (let i = 0; i < w * h; i++) data[i] = rgba[i * 4];
    return { width: w, height: h, data };
  }

  get levels(): number {
    return this.chainLevels;
  }

  /**
   * The box the rays are clipped to, texels: [0, cells] in x/y, heights (and water) in z, by
   * web/shaders/scene.json's rule (gl/scene_params.ts, the headless host's too).
   */
  rayBox(p: DrawParams): Box {
    const s = p.heightScale;
    const water = { water: p.settings.water, waterLevel: p.settings.waterLevel * s };
    if (p.stream) {
      const st = p.stream;
      return streamBox({ width: st.width, height: st.height, zmin: st.min * s, zmax: st.max * s, tileSize: st.pages.tileSize, hasColour: st.colour }, water);
    }
    const t = this.terrain!;
    return raycastBox(this.raycastTerrain(t, p), water);
  }

  private raycastTerrain(t: TerrainData, p: DrawParams) {
    return {
      size: [t.width, t.height] as [number, number],
      cells: leafCells(t.width, t.height, p.settings.surface, t.wrap),
      chainSize: this.chainSize,
      levels: this.chainLevels,
      wrap: t.wrap,
      hasColour: t.colour !== null,
      zmin: t.min * p.heightScale,
      zmax: t.max * p.heightScale,
      heightScale: p.heightScale,
    };
  }

  /** The effect settings the programs take (lengths in texels). */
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
    const t = this.terrain;
    const width = size?.width ?? gl.drawingBufferWidth;
    const height = size?.height ?? gl.drawingBufferHeight;
    const start = performance.now();
    // a surface change rebuilds the chain first: that pass sets its own framebuffer and viewport
    if (t) this.buildMaxMips(p.settings.surface);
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
    else if (t && this.heightsTex) {
      const prog = this.raycastProgram(p.settings, t.wrap);
      const u = prog.loc;
      gl.useProgram(prog.program);
      gl.bindVertexArray(this.vao);
      gl.activeTexture(gl.TEXTURE0);
      gl.bindTexture(gl.TEXTURE_2D, this.heightsTex);
      gl.activeTexture(gl.TEXTURE2);
      gl.bindTexture(gl.TEXTURE_2D, this.colourTex);
      gl.uniform1i(u("uHeights"), 0);
      gl.uniform1i(u("uColour"), 2);
      // every value from web/shaders/scene.json's rules, as the headless host sets them
      setUniforms(gl, u, raycastUniforms(this.raycastTerrain(t, p), this.effectInput(p), this.viewInput(p, width, height)));
      gl.enable(gl.DEPTH_TEST);
      gl.depthFunc(gl[SCENE.raster.raycastDepthFunc as "LEQUAL"]);
      // back faces only: they cover the box's silhouette from outside and surround the eye
      // inside; the shader recomputes every ray analytically either way
      gl.enable(gl.CULL_FACE);
      gl.cullFace(gl[SCENE.raster.cullFace as "FRONT"]);
      gl.drawArrays(gl.TRIANGLES, 0, 36);
    }
    if (sync) {
      const px = new Uint8Array(4);
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px); // waits for the GPU
    }
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    return { ms: performance.now() - start, width, height };
  }

  /** The camera as both programs take it: the view-projection over the draw box of `p`'s ray box. */
  private viewInput(p: DrawParams, width: number, height: number): ViewInput {
    const vp = boxViewProjection(p.view, width / height, drawBox(this.rayBox(p)), p.shift);
    const eye = eyeOf(p.view);
    const dir = vec3.normalize(vec3.create(), vec3.subtract(vec3.create(), vec3.fromValues(...p.view.target), eye));
    return { eye, viewDir: dir, ortho: p.view.projection === "orthographic", viewProj: vp,
             invViewProj: mat4.invert(mat4.create(), vp)!, viewport: [width, height], jitter: p.jitter };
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
    const terrain = { width: st.width, height: st.height, zmin: st.min * p.heightScale, zmax: st.max * p.heightScale, tileSize: st.pages.tileSize, hasColour: st.colour,
      metresPerUnit: p.settings.exaggeration / p.heightScale, heightScale: p.heightScale };
    setUniforms(gl, this.sky.loc, streamUniforms(terrain, this.effectInput(p), this.viewInput(p, width, height)));
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }

  /** The stream program over `st`'s drawn cut (the caller has cleared and set the viewport). */
  private drawStream(p: DrawParams, st: StreamFrame, width: number, height: number): void {
    if (st.nodes === 0) return; // the view sees none of the set: the sky alone
    const gl = this.gl;
    const prog = this.streamProgram(p.settings);
    const u = prog.loc;
    gl.useProgram(prog.program);
    gl.bindVertexArray(this.vao);
    st.pages.bind();
    gl.uniform1i(u("uPages"), 0);
    gl.uniform1i(u("uNodes"), 1);
    gl.uniform1i(u("uPageColour"), 2);
    const terrain = { width: st.width, height: st.height, zmin: st.min * p.heightScale, zmax: st.max * p.heightScale, tileSize: st.pages.tileSize, hasColour: st.colour,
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
