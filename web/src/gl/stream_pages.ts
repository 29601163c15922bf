/**
 * The GPU side of a streamed tile set: the page arrays and the node table that
 * web/shaders/stream.fragment.glsl reads (layout: web/src/stream/node_table.ts), allocated once.
 *
 * - unit 0 `uPages`: R32F TEXTURE_2D_ARRAY, T × T × layers, levels 0..log2(T): level 0 the
 *   samples (frame units, row 0 = south, VOID_HEIGHT holes), levels 1.. the page's max chain.
 * - unit 2 `uPageColour`: RGBA8 TEXTURE_2D_ARRAY, T × T × layers (row 0 = south), same layers:
 *   the colour tiles, or a client-side ramp of the heights (so every page has a colour layer).
 * - unit 1 `uNodes`: RGBA32F TEXTURE_2D, NODE_ROW texels a row (re-specified when it grows).
 *
 * `layers` is fixed at construction: GPU memory stays what the budget allows (budget.ts's
 * bytesPerPage × layers), whatever streams through.
 */
import { NODE_ROW } from "../stream/node_table";

export class StreamPages {
  readonly pages: WebGLTexture;
  readonly colour: WebGLTexture;
  readonly nodes: WebGLTexture;
  /** Levels of the height array: log2(T) + 1. */
  readonly levels: number;
  private nodeRows = 0;

  constructor(
    private readonly gl: WebGL2RenderingContext,
    readonly tileSize: number,
    readonly layers: number,
  ) {
    const T = tileSize;
    this.levels = Math.round(Math.log2(T)) + 1;
    this.pages = gl.createTexture()!;
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, this.pages);
    gl.texStorage3D(gl.TEXTURE_2D_ARRAY, this.levels, gl.R32F, T, T, layers);
    nearest(gl, gl.TEXTURE_2D_ARRAY, this.levels);
    this.colour = gl.createTexture()!;
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, this.colour);
    gl.texStorage3D(gl.TEXTURE_2D_ARRAY, 1, gl.RGBA8, T, T, layers);
    nearest(gl, gl.TEXTURE_2D_ARRAY, 1);
    this.nodes = gl.createTexture()!;
    gl.bindTexture(gl.TEXTURE_2D, this.nodes);
    nearest(gl, gl.TEXTURE_2D, 1);
  }

  /** Write level 0 and the max chain (levels 1..) of `layer` (frame units, row 0 south). */
  uploadHeights(layer: number, level0: Float32Array | null, chain: Float32Array[]): void {
    const gl = this.gl;
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, this.pages);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
    const T = this.tileSize;
    if (level0) gl.texSubImage3D(gl.TEXTURE_2D_ARRAY, 0, 0, 0, layer, T, T, 1, gl.RED, gl.FLOAT, level0);
    chain.forEach((lv, i) => {
      const s = T >> (i + 1);
      gl.texSubImage3D(gl.TEXTURE_2D_ARRAY, i + 1, 0, 0, layer, s, s, 1, gl.RED, gl.FLOAT, lv);
    });
  }

  /** Write the colour of `layer` (RGBA8, row 0 south). */
  uploadColour(layer: number, rgba: Uint8Array): void {
    const gl = this.gl;
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, this.colour);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    gl.texSubImage3D(gl.TEXTURE_2D_ARRAY, 0, 0, 0, layer, this.tileSize, this.tileSize, 1, gl.RGBA, gl.UNSIGNED_BYTE, rgba);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
  }

  /** Replace the node table (NODE_FIELDS × 4 floats a node). */
  setTable(data: Float32Array): void {
    const gl = this.gl;
    const texels = data.length / 4;
    const rows = Math.max(1, Math.ceil(texels / NODE_ROW));
    const padded = new Float32Array(rows * NODE_ROW * 4);
    padded.set(data);
    gl.bindTexture(gl.TEXTURE_2D, this.nodes);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
    if (rows !== this.nodeRows) {
      gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA32F, NODE_ROW, rows, 0, gl.RGBA, gl.FLOAT, padded);
      this.nodeRows = rows;
    } else {
      gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, NODE_ROW, rows, gl.RGBA, gl.FLOAT, padded);
    }
  }

  /** Bind the three textures to units 0, 1, 2. */
  bind(): void {
    const gl = this.gl;
    gl.activeTexture(gl.TEXTURE0);
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, this.pages);
    gl.activeTexture(gl.TEXTURE1);
    gl.bindTexture(gl.TEXTURE_2D, this.nodes);
    gl.activeTexture(gl.TEXTURE2);
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, this.colour);
    gl.activeTexture(gl.TEXTURE0);
  }

  dispose(): void {
    const gl = this.gl;
    gl.deleteTexture(this.pages);
    gl.deleteTexture(this.colour);
    gl.deleteTexture(this.nodes);
  }
}

function nearest(gl: WebGL2RenderingContext, target: number, levels: number): void {
  gl.texParameteri(target, gl.TEXTURE_MIN_FILTER, levels > 1 ? gl.NEAREST_MIPMAP_NEAREST : gl.NEAREST);
  gl.texParameteri(target, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
  gl.texParameteri(target, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
  gl.texParameteri(target, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
  gl.texParameteri(target, gl.TEXTURE_BASE_LEVEL, 0);
  gl.texParameteri(target, gl.TEXTURE_MAX_LEVEL, levels - 1);
}
