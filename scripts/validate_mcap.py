"""Validates every message of an MCAP file against its channel's JSON schema, with the
independent Python packages `mcap` and `jsonschema` (pip install mcap jsonschema), and
prints one JSON document: {"schemas": {topic: "ok" or why the schema itself is not a valid
draft-07 schema}, "validated": {topic: count}, "invalid": {topic: {"count", "first"}}}.
Used by the recording tests.

    python3 scripts/validate_mcap.py FILE.mcap
"""
import json
import sys

import jsonschema
from mcap.reader import make_reader

schemas = {}
validators = {}
validated = {}
invalid = {}
with open(sys.argv[1], "rb") as f:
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
        errors = list(validators[topic].iter_errors(json.loads(message.data)))
        if errors:
            bad = invalid.setdefault(topic, {"count": 0, "first": None})
            bad["count"] += 1
            if bad["first"] is None:
                e = errors[0]
                bad["first"] = f"{'/'.join(map(str, e.absolute_path))}: {e.message}"
        else:
            validated[topic] = validated.get(topic, 0) + 1
print(json.dumps({"schemas": schemas, "validated": validated, "invalid": invalid}))
