"""Reads an MCAP file with the independent Python `mcap` package (pip install mcap) and
prints one JSON document: message count per topic, each topic's schema name and encoding,
and the `seq` of every /cmd message in file order. Used by the recording tests.

    python3 scripts/read_mcap.py FILE.mcap
"""
import json
import sys

from mcap.reader import make_reader

topics = {}
schemas = {}
cmds = []
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages(log_time_order=False):
        topics[channel.topic] = topics.get(channel.topic, 0) + 1
        schemas[channel.topic] = [schema.name, schema.encoding, channel.message_encoding]
        if channel.topic == "/cmd":
            cmds.append(json.loads(message.data)["seq"])
    summary = reader.get_summary()
    total = summary.statistics.message_count if summary and summary.statistics else None
print(json.dumps({"topics": topics, "schemas": schemas, "cmds": cmds, "summary_count": total}))
