// The page's drawn views, made once and shared: the terrain map, the on-screen joystick
// and the rendered camera view (the classes live in map.js, joystick.js, camera.js).

import { TerrainMap } from "./map.js";
import { Joystick } from "./joystick.js";
import { CameraView } from "./camera.js";
import { $ } from "./state.js";

export const map = new TerrainMap($("map"));
export const joystick = new Joystick($("joystick"), $("knob"));
export const camera = new CameraView($("camera-view"));
