"""Reads an HdrHistogram interval log with the Python `hdrhistogram` package (a reader the
project did not write) and prints, per tag, the intervals added up: n, p50, p99 (ns), JSON."""
import json
import sys

from hdrh.histogram import HdrHistogram
from hdrh.log import HistogramLogReader

LOWEST, HIGHEST, SIGFIG = 1, 60_000_000_000, 3


def main(path):
    reader = HistogramLogReader(path, HdrHistogram(LOWEST, HIGHEST, SIGFIG))
    sums, intervals = {}, 0
    while True:
        h = reader.get_next_interval_histogram()
        if h is None:
            break
        intervals += 1
        tag = h.get_tag()
        if tag not in sums:
            sums[tag] = HdrHistogram(LOWEST, HIGHEST, SIGFIG)
        sums[tag].add(h)
    out = {
        tag: {
            "n": h.get_total_count(),
            "p50": h.get_value_at_percentile(50),
            "p99": h.get_value_at_percentile(99),
        }
        for tag, h in sums.items()
    }
    print(json.dumps({"intervals": intervals, "tags": out}))


if __name__ == "__main__":
    main(sys.argv[1])
