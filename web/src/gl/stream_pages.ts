/**
 * The GPU side of a streamed tile set: the page arrays and the node table that
 * web/shaders/stream.fragment.glsl reads (layout: web/src/stream/node_table.ts), allocated once.
 *
 * - unit 0 `uPages`: R32F TEXTURE_2D_ARRAY, T × T × layers, levels 0..log2(T): level 0 the
 *   samples (frame units, row 0 = south, VOID_HEIGHT holes), levels 1.. the page's max chain.
 * - unit 2 `uPageColour`: RGBA8 TEXTURE_2D_ARRAY, T × T × (layers + extra) (row 0 = south) with
 *   all mip levels 0..log2(T), built on the CPU (stream/colour_mips.ts; docs/imagery.md). Layers
 *   0..layers−1 go with the height layers: the colour tiles, or a client-side ramp of the heights
 *   (so every page has a colour layer); layers layers..layers+extra−1 hold the refinement colour
 *   tiles (zooms maxzoom + 1..color_maxzoom).
 * - unit 1 `uNodes`: RGBA32F TEXTURE_2D, NODE_ROW texels a row (re-specified when it grows).
 * - unit 3 `uColourNodes`: RGBA32F TEXTURE_2D, COLOUR_NODE_ROW texels a row: the colour node table.
 *
 * `layers` and `extra` are fixed at construction: GPU memory stays what the budget allows
 * (budget.ts's pageLayers: bytesPerPage × layers + colourLayerBytes × extra), whatever streams
 * through.
 */
import { colourMips } from "../stream/colour_mips";
import { COLOUR_NODE_ROW, NODE_ROW } from "../stream/node_table";

export class StreamPages {
  readonly pages: WebGLTexture;
  readonly colour: WebGLTexture;
  readonly nodes: WebGLTexture;
  readonly colourNodes: WebGLTexture;
  /** Levels of the height array and of the colour array: log2(T) + 1. */
  readonly levels: number;
  private nodeRows = 0;
  private colourRows = 0;

  /** layers: height pages (and their colour layers); extra: refinement colour layers (from layer `layers` on). */
  constructor(
    private readonly gl: WebGL2RenderingContext,
    readonly tileSize: number,
    readonly layers: number,
    readonly extra = 0,
  ) {
    const T = tileSize;
    this.levels = Math.round(Math.log2(T)) + 1;
    this.pages = gl.createTexture()!;
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, this.pages);
    gl.texStorage3D(gl.TEXTURE_2D_ARRAY, this.levels, gl.R32F, T, T, layers);
    nearest(gl, gl.TEXTURE_2D_ARRAY, this.levels);
    this.colour = gl.createTexture()!;
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, this.colour);
    gl.texStorage3D(gl.TEXTURE_2D_ARRAY, this.levels, gl.RGBA8, T, T, layers + extra);
    nearest(gl, gl.TEXTURE_2D_ARRAY, this.levels);
    this.nodes = gl.createTexture()!;
    gl.bindTexture(gl.TEXTURE_2D, this.nodes);
    nearest(gl, gl.TEXTURE_2D, 1);
    this.colourNodes = gl.createTexture()!;
    gl.bindTexture(gl.TEXTURE_2D, this.colourNodes);
    nearest(gl, gl.TEXTURE_2D, 1);
    this.setColourTable(new Float32Array(4)); // a defined texture before the first table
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

  /** Write the colour of `layer` (RGBA8, row 0 south) and its mip levels (colourMips). */
  uploadColour(layer: number, rgba: Uint8Array): void {
    const gl = this.gl;
    const T = this.tileSize;
    if (!(layer >= 0 && layer < this.layers + this.extra)) throw new Error(`colour layer ${layer} is outside 0..${this.layers + this.extra - 1}`);
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, this.colour);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    gl.texSubImage3D(gl.TEXTURE_2D_ARRAY, 0, 0, 0, layer, T, T, 1, gl.RGBA, gl.UNSIGNED_BYTE, rgba);
    colourMips(rgba, T).forEach((lv, i) => {
      const s = T >> (i + 1);
      gl.texSubImage3D(gl.TEXTURE_2D_ARRAY, i + 1, 0, 0, layer, s, s, 1, gl.RGBA, gl.UNSIGNED_BYTE, lv);
    });
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
  }

  /** Replace the node table (NODE_FIELDS × 4 floats a node). */
  setTable(data: Float32Array): void {
    this.nodeRows = upload(this.gl, this.nodes, data, NODE_ROW, this.nodeRows);
  }

  /** Replace the colour node table (COLOUR_NODE_FIELDS × 4 floats a node). */
  setColourTable(data: Float32Array): void {
    this.colourRows = upload(this.gl, this.colourNodes, data, COLOUR_NODE_ROW, this.colourRows);
  }

  /** Bind the four textures to units 0, 1, 2, 3. */
  bind(): void {
    const gl = this.gl;
    gl.activeTexture(gl.TEXTURE0);
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, this.pages);
    gl.activeTexture(gl.TEXTURE1);
    gl.bindTexture(gl.TEXTURE_2D, this.nodes);
    gl.activeTexture(gl.TEXTURE2);
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, this.colour);
    gl.activeTexture(gl.TEXTURE3);
    gl.bindTexture(gl.TEXTURE_2D, this.colourNodes);
    gl.activeTexture(gl.TEXTURE0);
  }

  dispose(): void {
    const gl = this.gl;
    gl.deleteTexture(this.pages);
    gl.deleteTexture(this.colour);
    gl.deleteTexture(this.nodes);
    gl.deleteTexture(this.colourNodes);
  }
}

/** Upload a table (4 floats a texel) into `tex`, `row` texels a row; re-specified when its rows change. Returns the rows. */
function upload(gl: WebGL2RenderingContext, tex: WebGLTexture, data: Float32Array, row: number, had: number): number {
  const rows = Math.max(1, Math.ceil(data.length / 4 / row));
  const padded = new Float32Array(rows * row * 4);
  padded.set(data);
  gl.bindTexture(gl.TEXTURE_2D, tex);
  gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
  if (rows !== had) gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA32F, row, rows, 0, gl.RGBA, gl.FLOAT, padded);
  else gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, row, rows, gl.RGBA, gl.FLOAT, padded);
  return rows;
}

function nearest(gl: WebGL2RenderingContext, target: number, levels: number): void {
  gl.texParameteri(target, gl.TEXTURE_MIN_FILTER, levels > 1 ? gl.NEAREST_MIPMAP_NEAREST : gl.NEAREST);
  gl.texParameteri(target, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
  gl.texParameteri(target, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
  gl.texParameteri(target, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
  gl.texParameteri(target, gl.TEXTURE_BASE_LEVEL, 0);
  gl.texParameteri(target, gl.TEXTURE_MAX_LEVEL, levels - 1);
}
