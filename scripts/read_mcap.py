"""Reads an MCAP file with the independent Python `mcap` package (pip install mcap) and
prints one JSON document: message count per topic, each topic's schema name and encoding,
the `seq` of every /cmd message in file order, every /mark message as written, the summary's message count, whether the
file is whole, and per topic whether its sequence numbers run 0, 1, 2, ... without a gap.
Used by the recording tests.

It streams the file record by record (no index needed), so a file cut short by a crash
reads up to the cut: `complete` is then false and `stopped` names why reading stopped.

    python3 scripts/read_mcap.py FILE.mcap
"""
import json
import sys

from mcap.records import Channel, Message, Schema, Statistics
from mcap.stream_reader import StreamReader

topics = {}
schemas = {}
cmds = []
marks = []
schema_of = {}
channel_of = {}
next_seq = {}
contiguous = {}
last_log_time = None
total = None
complete = True
stopped = None
with open(sys.argv[1], "rb") as f:
    try:
        for record in StreamReader(f, skip_magic=False).records:
            if isinstance(record, Schema):
                schema_of[record.id] = record
            elif isinstance(record, Channel):
                channel_of[record.id] = record
            elif isinstance(record, Statistics):
                total = record.message_count
            elif isinstance(record, Message):
                channel = channel_of[record.channel_id]
                schema = schema_of[channel.schema_id]
                topic = channel.topic
                topics[topic] = topics.get(topic, 0) + 1
                schemas[topic] = [schema.name, schema.encoding, channel.message_encoding]
                contiguous[topic] = contiguous.get(topic, True) and record.sequence == next_seq.get(topic, 0)
                next_seq[topic] = record.sequence + 1
                last_log_time = record.log_time if last_log_time is None else max(last_log_time, record.log_time)
                if topic == "/cmd":
                    cmds.append(json.loads(record.data)["seq"])
                if topic == "/mark":
                    marks.append(json.loads(record.data))
    except Exception as e:  # the cut: an incomplete record at the end
        complete = False
        stopped = f"{type(e).__name__}: {e}"
print(json.dumps({
    "topics": topics,
    "schemas": schemas,
    "cmds": cmds,
    "marks": marks,
    "summary_count": total,
    "complete": complete,
    "stopped": stopped,
    "contiguous": contiguous,
    "last_log_time": last_log_time,
}))
