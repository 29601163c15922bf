/**
 * The settings panel (lil-gui): traversal mode, surface model, exaggeration, light, shadows,
 * water, colour ramp, debug views, the streaming GPU budget. It edits a Settings object and calls
 * `onChange` (the budget: `setBudget`).
 */
import GUI from "lil-gui";
import { DEBUG_VIEWS, LIGHTS, MODES, RAMPS, SHADOWS, SURFACES, type Settings } from "../settings";

export interface Panel {
  gui: GUI;
  /** Refresh the controls after the settings changed elsewhere (the hash). */
  refresh(): void;
  /** Set the water-level slider's range (metres) to the dataset's heights. */
  setHeightRange(min: number, max: number): void;
}

/** The streaming controls: the GPU budget (MiB) and what applies a new one. */
export interface StreamControls {
  budget: number;
  setBudget(mb: number): void;
}

export function createPanel(
  container: HTMLElement,
  settings: Settings,
  onChange: (key: keyof Settings) => void,
  onScreenshot: (width: number, height: number) => void,
  stream?: StreamControls,
): Panel {
  // styles come from lil-gui's CSS file (imported in main.ts): injecting a <style> would break the CSP
  const gui = new GUI({ container, title: "Render", injectStyles: false, width: 260 });
  const changed = (key: keyof Settings) => () => onChange(key);
  gui.add(settings, "mode", [...MODES]).name("traversal").onChange(changed("mode"));
  gui.add(settings, "surface", [...SURFACES]).name("surface model").onChange(changed("surface"));
  gui.add(settings, "exaggeration", 0.1, 20, 0.1).name("vertical exaggeration").onChange(changed("exaggeration"));
  const light = gui.addFolder("Light");
  light.add(settings, "light", [...LIGHTS]).name("kind (ctrl-drag: point)").onChange(changed("light"));
  light.add(settings, "sunAzimuth", 0, 360, 1).name("sun azimuth °").onChange(changed("sunAzimuth"));
  light.add(settings, "sunElevation", 1, 90, 1).name("sun elevation °").onChange(changed("sunElevation"));
  light.add(settings, "shadows", [...SHADOWS]).name("shadows").onChange(changed("shadows"));
  const water = gui.addFolder("Water");
  water.add(settings, "water").name("on").onChange(changed("water"));
  const level = water.add(settings, "waterLevel", 0, 1000, 0.5).name("level (m)").onChange(changed("waterLevel"));
  gui.add(settings, "ramp", [...RAMPS]).name("colour ramp").onChange(changed("ramp"));
  gui.add(settings, "atmosphere").name("atmosphere (haze, sun)").onChange(changed("atmosphere"));
  gui.add(settings, "debug", [...DEBUG_VIEWS]).name("debug view").onChange(changed("debug"));
  if (stream) {
    // the budget applies when the edit ends (a new budget streams the set again)
    const st = { budget: stream.budget };
    gui
      .add(st, "budget", 16, 4096, 1)
      .name("GPU budget MB")
      .onFinishChange((mb: number) => stream.setBudget(mb));
  }
  const shot = { width: 0, height: 0, save: () => onScreenshot(shot.width, shot.height) };
  const shots = gui.addFolder("Screenshot (0 = canvas size)");
  shots.add(shot, "width", 0, 8192, 1).name("width px");
  shots.add(shot, "height", 0, 8192, 1).name("height px");
  shots.add(shot, "save").name("save PNG");
  shots.close();
  return {
    gui,
    refresh: () => gui.controllersRecursive().forEach((c) => c.updateDisplay()),
    setHeightRange: (min, max) => {
      level.min(Math.floor(min)).max(Math.ceil(max)).step(Math.max(0.01, (max - min) / 500));
      level.updateDisplay();
    },
  };
}
