"""Reads an MCAP file with the Python `mcap` package (Foxglove's reader, not the Rust crate
the project writes with) and prints what a test checks, JSON: the summary's statistics, each
topic's schema, encodings and message count, and the first and last state."""
import json
import sys

from mcap.reader import NonSeekingReader, make_reader


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics, first, last = {}, None, None
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            t = topics.setdefault(
                channel.topic,
                {
                    "schema": schema.name,
                    "schema_encoding": schema.encoding,
                    "message_encoding": channel.message_encoding,
                    "count": 0,
                },
            )
            t["count"] += 1
            if channel.topic == "/state":
                state = json.loads(message.data)
                state["log_time"] = message.log_time
                first = first or state
                last = state
    # What of `mcap doctor` this package does: every chunk's and the data section's CRC
    # checked while every record is read in file order.
    with open(path, "rb") as f:
        crc_checked = sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages())
    print(
        json.dumps(
            {
                "message_count": summary.statistics.message_count,
                "chunk_count": summary.statistics.chunk_count,
                "crc_checked_messages": crc_checked,
                "topics": topics,
                "first_state": first,
                "last_state": last,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
