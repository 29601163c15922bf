/**
 * The viewer's entry: the page's styles and the App (app.ts) started on the page. Only when the
 * page's query asks for it (`?testhook=1`, as the browser tests do) the test hook is loaded
 * first — a chunk of its own that the page otherwise never fetches.
 */
import "lil-gui/lil-gui.css";
import "./style.css";
import { App } from "./app";

const app = new App();
if (new URLSearchParams(location.search).get("testhook") === "1") {
  import("./test_hook")
    .then((m) => m.installTestHook(app))
    .catch((e) => console.error(`heightcast: the test hook did not load: ${e}`))
    .finally(() => app.start());
} else {
  app.start();
}
