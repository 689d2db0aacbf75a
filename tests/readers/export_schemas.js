// Writes Foxglove's published JSON Schemas (the @foxglove/schemas package) as one JSON
// object { "foxglove.SceneUpdate": {...}, "foxglove.Log": {...}, ... } to stdout.
const schemas = require("@foxglove/schemas/jsonschema");
const out = {};
for (const [name, schema] of Object.entries(schemas)) {
  out[schema.title || `foxglove.${name}`] = schema;
}
process.stdout.write(JSON.stringify(out));
