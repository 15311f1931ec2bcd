"""groundstation.mission.flightlog: the log's lines reach the file whole, once per batch."""

from __future__ import annotations

import json
import threading

from groundstation.mission.flightlog import FlightLog, read_log


def test_a_batch_writes_its_lines_and_another_threads_at_its_end_and_nested_ones_at_the_outermost(tmp_path):
    log = FlightLog(tmp_path / "f")
    path = tmp_path / "f" / "flight.jsonl"
    log.write("header", None, program="test")
    assert path.read_text().count("\n") == 1           # outside a batch: flushed line by line
    with log.batch():
        log.write("in", 0.04, event="Tick")
        other = threading.Thread(target=log.write, args=("frame", 0.05), kwargs={"index": 1})
        other.start()
        other.join()
        with log.batch():
            log.write("out", 0.04, action="DroneCommand")
        assert path.read_text().count("\n") == 1       # nothing yet, not even the inner batch's
    lines = path.read_text().splitlines()
    assert [json.loads(line)["kind"] for line in lines] == ["header", "in", "frame", "out"]
    log.close()
    assert len(read_log(tmp_path / "f")) == 4


def test_a_batch_that_raises_still_writes_what_it_had(tmp_path):
    log = FlightLog(tmp_path / "f")
    try:
        with log.batch():
            log.write("in", 0.0, event="Tick")
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        pass
    assert (tmp_path / "f" / "flight.jsonl").read_text().count("\n") == 1
    log.close()
