/// <reference types="vitest/config" />
import { defineConfig } from "vite";

// The client lives in web/; shaders are imported from web/shaders as raw text (?raw), the same
// files the headless renderer reads from disk. The build must stay CSP-clean: no inline scripts
// (Vite emits module <script src> tags), workers as separate files, styles as <link>.
export default defineConfig({
  root: "web",
  base: "/",
  build: { outDir: "dist", emptyOutDir: true, target: "es2022", assetsInlineLimit: 0, modulePreload: { polyfill: false } },
  worker: { format: "es" },
  test: { root: ".", include: ["tests/web/**/*.test.ts"], environment: "node" },
});
