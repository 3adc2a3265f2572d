"""What a log would weigh with its ticks stored by columns: the route to a smaller log
that docs/performance.md measures, not the log's format.

``python benchmarks/log_by_columns.py LOG.mcap`` rewrites the ``/vsqp/tick`` messages of
a log (``vsqp-link hil -s paper --noise`` is the benchmark's) as blocks of K ticks, each
float's K values side by side, with the same writer settings as the recorder (zstd,
512 KiB chunks) and every other channel as it is, and prints MB per simulated minute
for each K: the floats by columns, and by columns with their bytes shuffled (each
float's four bytes in four planes, as Blosc and HDF5's shuffle filter store them).
The values are the log's own (already rounded to their resolutions), so the figures
keep every value at its stated resolution.
"""

from __future__ import annotations

import io
import struct
import sys

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from vsqp_link.logs.cdr import CdrLayout
from vsqp_link.logs.schemas import TICK

BLOCKS = (1, 10, 50, 250, 500)
"""Ticks a block (at 500 Hz, 10 ticks are 20 ms)."""


def rewrite(path: str, block: int, shuffle: bool) -> float:
    """MB per simulated minute of the log at ``path`` with its ticks in blocks of
    ``block`` (``shuffle``: their float bytes in planes)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        stats = summary.statistics
        minutes = (stats.message_end_time - stats.message_start_time) / 6e10
        messages = [(c, m) for _, c, m in reader.iter_messages()]
    schema = next(c.schema_id for c, _ in messages if c.topic == TICK)
    layout = CdrLayout(summary.schemas[schema].data.decode())
    end = layout.float_offset + layout.n_floats * np.dtype(layout.dtype).itemsize
    out = io.BytesIO()
    writer = Writer(out, compression=CompressionType.ZSTD, chunk_size=512 * 1024)
    writer.start()
    schemas = {
        i: writer.register_schema(s.name, s.encoding, s.data) for i, s in summary.schemas.items()
    }
    channels = {
        i: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id])
        for i, c in summary.channels.items()
    }
    ticks = [m for c, m in messages if c.topic == TICK]
    floats = np.array([layout.floats(m.data) for m in ticks], dtype=layout.dtype)
    tick_channel = next(c.id for c, _ in messages if c.topic == TICK)
    pending = 0  # the ticks go out a block at a time, where the block's last one was
    for c, m in messages:
        if c.topic != TICK:
            writer.add_message(channels[c.id], m.log_time, m.data, m.log_time)
            continue
        pending += 1
        if pending % block and pending != len(ticks):
            continue
        first = (pending - 1) // block * block
        columns = floats[first:pending].T.tobytes()
        if shuffle:
            size = np.dtype(layout.dtype).itemsize
            columns = np.frombuffer(columns, np.uint8).reshape(-1, size).T.tobytes()
        stamps = np.array([t.log_time for t in ticks[first:pending]], np.int64)
        tails = b"".join(t.data[end:] for t in ticks[first:pending])
        body = struct.pack("<I", pending - first) + stamps.tobytes() + columns + tails
        writer.add_message(channels[tick_channel], m.log_time, body, m.log_time)
    writer.finish()
    return len(out.getvalue()) / 1e6 / minutes


if __name__ == "__main__":
    log = sys.argv[1]
    print(f"{'ticks a block':>14} {'by columns':>11} {'shuffled':>9}  (MB per simulated minute)")
    for k in BLOCKS:
        print(f"{k:>14} {rewrite(log, k, False):>11.2f} {rewrite(log, k, True):>9.2f}")
