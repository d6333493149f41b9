// Prints Foxglove's published JSON schemas (npm `@foxglove/schemas`) as one JSON object
// keyed by schema name ({"foxglove.SceneUpdate": {...}, ...}): what the recording tests
// validate the Foxglove messages of a recording against.
//
//     node tests/peers/foxglove_schemas.mjs
import { createRequire } from "node:module";

const schemas = createRequire(import.meta.url)("@foxglove/schemas/jsonschema");

const out = {};
for (const s of Object.values(schemas)) {
  if (s && typeof s === "object" && typeof s.title === "string") out[s.title] = s;
}
console.log(JSON.stringify(out));
