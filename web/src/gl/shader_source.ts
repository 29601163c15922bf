/**
 * The include convention of web/shaders (README.md there), browser side. The Python twin is
 * server/headless/programs.py:expand_source; tests/render/test_shader_source_parity.py proves both
 * give identical text for every shader file.
 *
 * A line whose only content is `#include "NAME"` is replaced by the text of web/shaders/NAME,
 * recursively; a file already included in this expansion is replaced by nothing (include once);
 * an include cycle is an error; line endings become "\n"; every included text ends with exactly
 * one newline. `defines` become `#define NAME VALUE` lines right after the `#version` line.
 * Pure function: `read(name)` supplies file texts (Vite's ?raw imports, or files on disk).
 */

const INCLUDE_RE = /^[ \t]*#include[ \t]+"([^"]+)"[ \t]*$/;

export class ShaderSourceError extends Error {
  constructor(message: string) {
    super(message);
    this.name = "ShaderSourceError";
  }
}

function normalise(text: string): string {
  return text.replace(/\r\n/g, "\n").replace(/\r/g, "\n").replace(/\n+$/, "") + "\n";
}

/** The expanded GLSL of web/shaders/NAME. */
export function expandSource(
  name: string,
  read: (name: string) => string,
  defines?: Record<string, string>,
): string {
  const seen = new Set<string>();
  const expand = (n: string, chain: string[]): string => {
    seen.add(n);
    const lines = normalise(read(n)).split("\n").slice(0, -1);
    let out = "";
    lines.forEach((line, i) => {
      const m = INCLUDE_RE.exec(line);
      if (!m) {
        out += line + "\n";
        return;
      }
      const inc = m[1];
      if (chain.includes(inc)) throw new ShaderSourceError(`${n}:${i + 1}: include cycle through '${inc}'`);
      if (!seen.has(inc)) out += expand(inc, [...chain, inc]);
    });
    return out;
  };
  let text = expand(name, [name]);
  if (defines && Object.keys(defines).length > 0) {
    const lines = text.split("\n");
    if (!lines[0].startsWith("#version")) {
      throw new ShaderSourceError(`${name}: first line must be #version, got '${lines[0]}'`);
    }
    const extra = Object.entries(defines).map(([k, v]) => `#define ${k} ${v}`);
    text = [lines[0], ...extra, ...lines.slice(1)].join("\n");
  }
  return text;
}
