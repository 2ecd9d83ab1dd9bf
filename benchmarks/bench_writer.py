"""The recorder's MCAP writer: the `mcap` package (what tools/recording.py uses) against foxglove-sdk's own writer,
on the messages of a real recording, both chunked, indexed and zstd, a chunk closed every half second of log time
as the recorder does, compression in the writing thread for both (the SDK's default spreads it over more threads).

    python benchmarks/bench_writer.py FILE.mcap [--repeat 3]

prints per writer: the best of the runs in ms (and us per message), the file size, and the messages the
indexed reader finds in it.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from tools import recording  # noqa: E402

HALF_SECOND = 500_000_000  # ns


def with_mcap(records, path: str) -> None:
    with open(path, "wb") as f:
        log = recording.McapLog(f)
        last = records[0][2].log_time
        for schema, channel, m in records:
            log.write_data(channel.topic, schema.name, recording.Encoding(schema.encoding, bytes(schema.data), channel.message_encoding),
                           m.data, m.log_time, m.publish_time)
            if m.log_time - last >= HALF_SECOND:
                log.flush()
                last = m.log_time
        log.finish()


def with_sdk(records, path: str) -> None:
    import foxglove
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    ctx = foxglove.Context()
    writer = foxglove.open_mcap(path, allow_overwrite=True, context=ctx,
                                writer_options=MCAPWriteOptions(compression=MCAPCompression.Zstd, compression_threads=0))
    channels = {}
    last = records[0][2].log_time
    for schema, channel, m in records:
        ch = channels.get(channel.topic)
        if ch is None:
            ch = channels[channel.topic] = foxglove.Channel(
                channel.topic, schema=foxglove.Schema(name=schema.name, encoding=schema.encoding, data=bytes(schema.data)),
                message_encoding=channel.message_encoding, context=ctx)
        ch.log(m.data, log_time=m.log_time)
        if m.log_time - last >= HALF_SECOND:
            writer.flush()
            last = m.log_time
    writer.close()


def indexed_count(path: str) -> int:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    records = list(recording.read_records(a.file))
    with tempfile.TemporaryDirectory() as tmp:
        for name, write in (("mcap", with_mcap), ("foxglove-sdk", with_sdk)):
            path = os.path.join(tmp, f"{name}.mcap")
            best = min(_timed(write, records, path) for _ in range(a.repeat))
            print(f"{name}: {best * 1e3:.0f} ms ({best / len(records) * 1e6:.1f} us a message), {os.path.getsize(path)} bytes, "
                  f"{indexed_count(path)} of {len(records)} messages indexed")


def _timed(write, records, path) -> float:
    t0 = time.process_time()
    write(records, path)
    return time.process_time() - t0


if __name__ == "__main__":
    main()
