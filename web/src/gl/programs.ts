/**
 * Shader programs from web/shaders (the only copy of shader code), imported as raw text by Vite
 * and expanded with the shared include convention (shader_source.ts; server/headless/programs.py
 * expands the same files the same way).
 */
import { expandSource } from "./shader_source";

const FILES = import.meta.glob("../../shaders/*.glsl", { query: "?raw", import: "default", eager: true }) as Record<
  string,
  string
>;

/** The text of web/shaders/NAME (throws naming the file when it is missing). */
export function readShader(name: string): string {
  const text = FILES[`../../shaders/${name}`];
  if (text === undefined) throw new Error(`shader file ${name} is not in web/shaders`);
  return text;
}

export class ShaderError extends Error {
  constructor(message: string) {
    super(message);
    this.name = "ShaderError";
  }
}

function compile(gl: WebGL2RenderingContext, type: number, name: string, defines?: Record<string, string>): WebGLShader {
  const sh = gl.createShader(type)!;
  gl.shaderSource(sh, expandSource(name, readShader, defines));
  gl.compileShader(sh);
  if (!gl.getShaderParameter(sh, gl.COMPILE_STATUS) && !gl.isContextLost()) {
    const log = gl.getShaderInfoLog(sh);
    gl.deleteShader(sh);
    throw new ShaderError(`${name} does not compile: ${log}`);
  }
  return sh;
}

export interface Program {
  program: WebGLProgram;
  /** Uniform locations by name (null for names the linker dropped). */
  loc: (name: string) => WebGLUniformLocation | null;
}

/**
 * Compile and link web/shaders/VERTEX + FRAGMENT, with `defines` as `#define NAME VALUE` lines
 * after `#version` in both (as server/headless/programs.py); errors carry the driver's info log.
 */
export function linkProgram(
  gl: WebGL2RenderingContext,
  vertex: string,
  fragment: string,
  defines?: Record<string, string>,
): Program {
  const program = gl.createProgram()!;
  gl.attachShader(program, compile(gl, gl.VERTEX_SHADER, vertex, defines));
  gl.attachShader(program, compile(gl, gl.FRAGMENT_SHADER, fragment, defines));
  gl.linkProgram(program);
  if (!gl.getProgramParameter(program, gl.LINK_STATUS) && !gl.isContextLost()) {
    throw new ShaderError(`${vertex} + ${fragment} do not link: ${gl.getProgramInfoLog(program)}`);
  }
  const cache = new Map<string, WebGLUniformLocation | null>();
  return {
    program,
    loc: (name) => {
      if (!cache.has(name)) cache.set(name, gl.getUniformLocation(program, name));
      return cache.get(name)!;
    },
  };
}
