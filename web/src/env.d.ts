declare module "lil-gui/lil-gui.css";
