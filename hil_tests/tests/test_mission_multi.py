"""The flight past two obstacles in line (issue 15's "Why"), in the rig: the real firmware on simnano,
the simulated AR.Drone 2.0 and its video, the vision, the ground station's mission.

The second obstacle comes into the beam while the drone returns to the take-off line after the
first; the front wall stands 0.7 m past the goal line. The mission must approach the second one
cleanly (three TRIGGERs at 150/135/120 cm, not one at 94 cm), avoid it, and land at the goal
without taking the wall for an obstacle.
"""

from __future__ import annotations

import pytest

SCENARIO = "multi-two-in-line"


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    from hilrig.closedloop import fly
    from hilrig.nano import build

    build()
    return fly(SCENARIO, tmp_path_factory.mktemp("two-in-line"), max_seconds=300.0)


def test_two_obstacles_in_line_are_both_avoided_and_the_goal_is_reached(flight):
    c = flight.checks
    assert c["collisions"] == [] and not c["left_room"]
    assert c["min_clearance_m"] is not None and c["min_clearance_m"] > 0.0
    first, second = c["obstacles"]
    for passage in (first, second):
        assert passage["passed"] and passage["side_free"], passage
        assert passage["min_gap_m"] > 0.26, passage      # the hull beside each box, not over it
    # the way back to the line after the first avoidance is sideways, then the Nano is re-armed there
    states = c["states"]
    assert states.count("SIDESTEP") >= 2 and "RETURN_TO_LINE" in states
    i = states.index("RETURN_TO_LINE")
    assert states[i + 1:i + 3] == ["REARM", "CRUISE"]
    assert "no clear lane" not in c["reason"]
    assert c["outcome"] == "goal reached" and c["landed"]
    assert c["final_true_position"]["x"] >= c["goal_x"] - 0.2
    assert flight.finished.success and flight.ok


def test_the_second_approach_is_triggered_cleanly(flight):
    c = flight.checks
    # each decision came from a clean approach of three TRIGGERs, the frames near their distances
    cycles = sorted({f["cycle"] for f in c["frames"]})
    decided = [cy for cy in cycles if sorted(f["index"] for f in c["frames"] if f["cycle"] == cy) == [1, 2, 3]]
    assert len(decided) >= 2, c["frames"]
    for f in c["frames"]:
        if f["cycle"] in decided[-2:] and f["true_cm_at_capture"] is not None:
            assert abs(f["true_cm_at_capture"] - (165 - 15 * f["index"])) <= 10.0, f


# --- an obstacle in the hull's way beside the beam ------------------------------------------------------------
OFF_HEADING = __import__("pathlib").Path(__file__).parent / "data" / "staggered-off-heading.json"


@pytest.fixture(scope="module")
def off_heading_flight(tmp_path_factory):
    from hilrig.closedloop import fly
    from hilrig.nano import build

    build()
    return fly(str(OFF_HEADING), tmp_path_factory.mktemp("off-heading"), max_seconds=300.0)


def test_the_camera_watch_slides_clear_of_a_box_the_beam_passes_beside(off_heading_flight):
    """The slalom flown 2.26 degrees off the room's axis (campaign trial 2, a collision before the watch):
    by the third box the beam passes 0.2 m beside it, inside the hull's width. The camera's cruise watch
    sees it, the drone stops and slides clear, and passes it with the hull's margin."""
    c = off_heading_flight.checks
    assert c["collisions"] == [] and not c["left_room"]
    assert c["min_clearance_m"] is not None and c["min_clearance_m"] > 0.1
    assert all(p["passed"] for p in c["obstacles"]), c["obstacles"]
    assert "SLIDE_CLEAR" in c["states"], c["states"]
    assert c["outcome"] == "goal reached" and c["landed"]
    assert off_heading_flight.finished.success


def _row(x, y):
    return {"t": 0.0, "x": x, "y": y}


def test_a_slalom_box_is_judged_the_shorter_way_round_from_where_the_drone_met_it():
    from hilrig.closedloop import obstacle_passages
    from hilrig.world import load_scenario

    sc = load_scenario("multi-three-staggered")
    second = sc.obstacles[1]
    x0, x1, y0, y1 = sc.world.boxes[second.index].footprint()     # 0.2 m left of the line

    def judged(y_met, y_pass):
        approach = [_row(x, y_met) for x in (x0 - 2.0, x0 - 1.6, x0 - 1.4, x0 - 1.2)]
        past = [_row(x, y_pass) for x in (x0 - 0.3, x0 + 0.2, x1 + 0.3)]
        return obstacle_passages(sc, approach + past)[1]

    on_line = judged(0.0, -0.7)                   # met on the line: right is shorter (0.2 against 0.6)
    assert on_line["preferred_side"] == "right" and on_line["side_preferred"] and on_line["met_at_y_m"] == 0.0
    assert judged(0.0, 1.0)["side_preferred"] is False
    middle = judged(0.19, 1.0)                    # met in front of its middle: either way is as short
    assert middle["preferred_side"] is None and middle["side_preferred"] and middle["preferred_from_line"] == "right"
    assert judged(0.9, 1.0)["preferred_side"] == "left"        # met already left of its middle
    # the boxes without preferred_by keep the scenario's side
    first = obstacle_passages(sc, [_row(1.0, 0.0), _row(4.0, -0.8)])[0]
    assert first["preferred_side"] is None and "met_at_y_m" not in first
