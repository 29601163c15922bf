import { defineConfig } from "vite";

// The client lives in web/; shaders are imported from web/shaders as raw text (?raw), the same
// files the headless renderer reads from disk.
export default defineConfig({
  root: "web",
  base: "/",
  build: { outDir: "dist", emptyOutDir: true, target: "es2022" },
  test: { root: ".", include: ["tests/web/**/*.test.ts"], environment: "node" },
});
