#!/usr/bin/env python3
"""Checks HdrHistogram interval logs with Java's HistogramLogProcessor (a reader the project
did not write; Debian: apt-get install libhdrhistogram-java) against a JSON summary's figures.

    python3 tests/java/hlog_java.py SUMMARY.json LOG.hlog [LOG.hlog ...]

SUMMARY.json is a `plant-summary.json` / `controller-summary.json` (its `metrics`: tag ->
{n, p50, p99}) or any JSON whose `metrics` has that shape. For every tag of every log, the
processor's accumulated count, p50 and p99 (the last line's Total_ columns, values in ns) are
printed beside the summary's; they agree when the count is equal and each percentile is within
the histogram's precision (3 significant digits: 0.1 %, plus one unit). Exit 1 on a
disagreement, 2 when Java or the jar is missing or a file cannot be read.
"""
import csv
import io
import json
import os
import subprocess
import sys
import tempfile

JAR = os.environ.get("HDRHISTOGRAM_JAR", "/usr/share/java/hdrhistogram.jar")
PROCESSOR = "org.HdrHistogram.HistogramLogProcessor"


def processor(*args):
    out = subprocess.run(
        ["java", "-cp", JAR, PROCESSOR, *args], capture_output=True, text=True
    )
    if out.returncode != 0:
        sys.exit(f"error: {PROCESSOR} {' '.join(args)}: {out.stderr.strip()}")
    return out.stdout


def tags(log):
    listed = processor("-i", log, "-listtags")
    return [t.strip() for t in listed.splitlines() if t.strip() and "Tags" not in t]


def totals(log, tag):
    """Total count, p50, p99 of `tag` in `log`, as the processor accumulates the intervals."""
    # With -o the interval lines (and their running totals) go to that file, the
    # percentile distribution to FILE.hgrm; stdout then holds neither.
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "intervals")
        processor("-i", log, "-tag", tag, "-csv", "-outputValueUnitRatio", "1", "-o", out)
        with open(out) as f:
            text = f.read()
    rows = [r for r in csv.reader(io.StringIO(text)) if r and not r[0].startswith("#")]
    header, last = rows[0], rows[-1]
    col = {name.strip('"'): i for i, name in enumerate(header)}
    return (
        int(float(last[col["Total_Count"]])),
        float(last[col["Total_50%"]]),
        float(last[col["Total_99%"]]),
    )


def close(a, b):
    return abs(a - b) <= 1 + 1e-3 * max(a, b)


def main(summary_path, logs):
    if not os.path.exists(JAR):
        sys.exit(f"error: {JAR} not found (apt-get install libhdrhistogram-java, or set HDRHISTOGRAM_JAR)")
    with open(summary_path) as f:
        metrics = json.load(f)["metrics"]
    bad = 0
    for log in logs:
        for tag in tags(log):
            n, p50, p99 = totals(log, tag)
            ours = metrics.get(tag)
            if ours is None:
                print(f"{log} {tag}: not in {summary_path}")
                bad += 1
                continue
            ok = n == ours["n"] and close(p50, ours["p50"]) and close(p99, ours["p99"])
            bad += not ok
            print(
                f"{'ok ' if ok else 'BAD'} {os.path.basename(log)} {tag}: java n={n} p50={p50:.0f} "
                f"p99={p99:.0f}; json n={ours['n']} p50={ours['p50']} p99={ours['p99']}"
            )
    return 1 if bad else 0


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    sys.exit(main(sys.argv[1], sys.argv[2:]))
