"""Counts the messages of an MCAP recording per channel topic with the Python `mcap` package
(a reader nobody in snake-rl wrote) and prints them as one JSON object.

    target/pyenv/bin/python deploy/tests/mcap_count.py FILE

The file is read linearly (`StreamReader`, chunk and data CRCs checked), so a recording whose
recorder was killed (no summary, no footer, perhaps a torn last chunk) is read up to its last
complete chunk, and "complete" is false. A finished recording is also read through its
summary (`make_reader`: the statistics record and the chunk indexes), and both must agree
with the linear read. Output:

    {"complete": bool, "torn": null | "why the read stopped", "chunks": n, "messages": n,
     "per_channel": {topic: n}, "profile": str, "metadata": {name: {key: value}},
     "summary_per_channel": {topic: n} | null, "indexed_per_channel": {topic: n} | null}

Exits 1, with the reason on stderr, if the file is damaged before its end or its summary
disagrees with its data.
"""

import json
import os
import struct
import sys

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata
from mcap.stream_reader import StreamReader, breakup_chunk


def linear(path):
    """The linear read: counts, metadata, and whether the footer was reached."""
    out = {
        "complete": False,
        "torn": None,
        "chunks": 0,
        "messages": 0,
        "per_channel": {},
        "profile": None,
        "metadata": {},
    }
    topics = {}

    def take(rec):
        if isinstance(rec, Channel):
            topics[rec.id] = rec.topic
        elif isinstance(rec, Message):
            topic = topics[rec.channel_id]
            out["per_channel"][topic] = out["per_channel"].get(topic, 0) + 1
            out["messages"] += 1

    size = os.path.getsize(path)
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, emit_chunks=True, validate_crcs=True).records:
                if isinstance(rec, Chunk):
                    inner = breakup_chunk(rec, validate_crc=True)  # whole chunk, or nothing
                    out["chunks"] += 1
                    for r in inner:
                        take(r)
                elif isinstance(rec, Header):
                    out["profile"] = rec.profile
                elif isinstance(rec, Metadata):
                    out["metadata"][rec.name] = dict(rec.metadata)
                elif isinstance(rec, Footer):
                    out["complete"] = True
                else:
                    take(rec)
        except (McapError, ValueError, struct.error, KeyError) as e:
            if out["complete"] or f.tell() < size:
                raise SystemExit(f"{path}: damaged at byte {f.tell()} of {size}: {e!r}")
            out["torn"] = f"{type(e).__name__} at the end of the file"
    return out


def by_topic(summary, counts):
    return {summary.channels[cid].topic: n for cid, n in counts.items()}


def main(path):
    out = linear(path)
    out["summary_per_channel"] = None
    out["indexed_per_channel"] = None
    if out["complete"]:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            stats = by_topic(summary, summary.statistics.channel_message_counts)
            indexed = {}
            for _schema, channel, _message in reader.iter_messages():
                indexed[channel.topic] = indexed.get(channel.topic, 0) + 1
        out["summary_per_channel"] = stats
        out["indexed_per_channel"] = indexed
        if stats != out["per_channel"] or indexed != out["per_channel"]:
            print(json.dumps(out), file=sys.stderr)
            raise SystemExit(f"{path}: the summary disagrees with the data")
    print(json.dumps(out, sort_keys=True))


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    main(sys.argv[1])
