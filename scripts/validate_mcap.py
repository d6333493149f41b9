"""Validates every message of an MCAP file against its channel's JSON schema, with the
independent Python packages `mcap` and `jsonschema` (pip install mcap jsonschema), and
prints one JSON document: {"schemas": {topic: "ok" or why the schema itself is not a valid
draft-07 schema}, "validated": {topic: count}, "invalid": {topic: {"count", "first"}}}.
Given a JSON file of published schemas keyed by schema name (Foxglove's, from
`tests/peers/foxglove_schemas.mjs`), messages whose schema has that name are validated
against the published one too: "published": {topic: count}, "published_invalid": {...}.
Used by the recording tests.

    python3 scripts/validate_mcap.py [--published PUBLISHED.json] FILE.mcap
"""
import json
import sys

import jsonschema
from mcap.reader import make_reader

args = sys.argv[1:]
published = {}
if args[:1] == ["--published"]:
    published = json.load(open(args[1]))
    args = args[2:]
published_validators = {}
published_ok = {}
published_invalid = {}
schemas = {}
validators = {}


def check(validator, data, topic, ok, bad):
    """Counts `data` as valid on `topic` in `ok`, or as invalid in `bad` with its first error."""
    errors = list(validator.iter_errors(data))
    if not errors:
        ok[topic] = ok.get(topic, 0) + 1
        return
    entry = bad.setdefault(topic, {"count": 0, "first": None})
    entry["count"] += 1
    if entry["first"] is None:
        e = errors[0]
        entry["first"] = f"{'/'.join(map(str, e.absolute_path))}: {e.message}"


validated = {}
invalid = {}
with open(args[0], "rb") as f:
    for schema, channel, message in make_reader(f).iter_messages():
        topic = channel.topic
        if topic not in validators:
            doc = json.loads(schema.data)
            try:
                jsonschema.Draft7Validator.check_schema(doc)
                schemas[topic] = "ok"
            except jsonschema.SchemaError as e:
                schemas[topic] = e.message
            validators[topic] = jsonschema.Draft7Validator(doc)
        data = json.loads(message.data)
        if schema.name in published:
            if topic not in published_validators:
                published_validators[topic] = jsonschema.Draft7Validator(published[schema.name])
            check(published_validators[topic], data, topic, published_ok, published_invalid)
        check(validators[topic], data, topic, validated, invalid)
print(json.dumps({
    "schemas": schemas,
    "validated": validated,
    "invalid": invalid,
    "published": published_ok,
    "published_invalid": published_invalid,
}))
