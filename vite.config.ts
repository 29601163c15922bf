/// <reference types="vitest/config" />
import { fileURLToPath } from "node:url";
import { defineConfig } from "vite";

// The client lives in web/; shaders are imported from web/shaders as raw text (?raw), the same
// files the headless renderer reads from disk. The build must stay CSP-clean: no inline scripts
// (Vite emits module <script src> tags), workers as separate files, styles as <link>.
export default defineConfig({
  root: "web",
  base: "/",
  // lil-gui's stylesheet is not in its package exports; the viewer links it as a file (a <style>
  // injected at run time would need 'unsafe-inline' in the CSP)
  resolve: {
    alias: { "lil-gui/lil-gui.css": fileURLToPath(new URL("node_modules/lil-gui/dist/lil-gui.css", import.meta.url)) },
  },
  build: { outDir: "dist", emptyOutDir: true, target: "es2022", assetsInlineLimit: 0, modulePreload: { polyfill: false } },
  worker: { format: "es" },
  // `npm run dev`: the API of a `heightcast serve` on its default port behind the dev server
  server: { proxy: { "/api": process.env.HEIGHTCAST_API ?? "http://127.0.0.1:8000" } },
  test: { root: ".", include: ["tests/web/**/*.test.ts"], environment: "node" },
});
