"""Reads a run directory's TensorBoard events with TensorBoard's own reader and checks
them against its progress.txt: every column's value at each row's TotalEnvInteracts, and
the updates' losses at consecutive update counts.

Usage: python tests/read_tensorboard.py RUN_DIR   (prints "ok" and the counts, or fails)
"""

import math
import sys
from pathlib import Path

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def main(run_dir: Path) -> None:
    header, *rows = (line.split("\t") for line in (run_dir / "progress.txt").read_text().splitlines())
    rows = [dict(zip(header, map(float, row))) for row in rows]
    events = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    events.Reload()
    tags = set(events.Tags()["scalars"])
    checked = 0
    for column in header:
        expected = {int(row["TotalEnvInteracts"]): row[column] for row in rows if not math.isnan(row[column])}
        if not expected:
            assert column not in tags, f"{column} is nan in every row but has events"
            continue
        written = {event.step: event.value for event in events.Scalars(column)}
        assert written.keys() == expected.keys(), f"{column}: steps {sorted(written)} != {sorted(expected)}"
        for step, value in expected.items():
            # progress.txt prints six decimals; the event holds the f32 of the same value.
            tolerance = 1e-6 + 1e-6 * abs(value)
            assert abs(written[step] - value) <= tolerance, f"{column} at {step}: {written[step]} != {value}"
            checked += 1
    # Updates are numbered as their reports arrive, which may be after the last row.
    losses_q = events.Scalars("update/LossQ")
    assert [e.step for e in losses_q] == list(range(1, len(losses_q) + 1)), "update counts skip or repeat"
    assert all(math.isfinite(e.value) and e.value >= 0 for e in losses_q), "a critic loss is not a loss"
    losses_pi = events.Scalars("update/LossPi")
    assert 0 < len(losses_pi) <= len(losses_q), (len(losses_pi), len(losses_q))
    print(f"ok: {checked} progress values, {len(losses_q)} critic and {len(losses_pi)} actor losses")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
