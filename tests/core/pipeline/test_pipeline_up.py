"""Which way is up: the cues that tell the floor from the ceiling in rooms with little in them."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from manhattan_mesh.core.inputs import PointCloud
from manhattan_mesh.core.pipeline import up as up_module
from manhattan_mesh.core.synthetic import Box, Room, make_room, sample_cloud

#: Lay the room on its side (-90 degrees about y): up is then the input's -x,
#: an axis neither of the input-axes priors (+z, +y) favours over +x.
ON_ITS_SIDE = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


@pytest.fixture()
def decisions(monkeypatch: pytest.MonkeyPatch) -> list[up_module.UpDecision]:
    """Every up decision the pipeline takes while the test runs."""
    import sys

    import manhattan_mesh.core.pipeline.reconstruct  # noqa: F401  (the module, not the function)

    module = sys.modules["manhattan_mesh.core.pipeline.reconstruct"]
    taken: list[up_module.UpDecision] = []
    original = module.decide_up

    def spy(*args: Any, **kwargs: Any) -> up_module.UpDecision:
        decision = original(*args, **kwargs)
        taken.append(decision)
        return decision

    monkeypatch.setattr(module, "decide_up", spy)
    return taken


def _decide(room: Room, seed: int, decisions: list[up_module.UpDecision],
            turn: np.ndarray | None = None) -> tuple[Any, up_module.UpDecision, int, np.ndarray]:
    """Reconstruct a 60k-point cloud of ``room`` (turned by ``turn``, input frame).

    Returns the reconstruction, its up decision, the index of the true up among
    the candidates (0+, 0-, 1+, 1-, 2+, 2-) and the true up in the input frame.
    """
    from manhattan_mesh.core.pipeline import reconstruct

    cloud, _ = sample_cloud(room, np.random.default_rng(seed), n_points=60_000, pose=False,
                            outliers=False)
    up_input = np.array([0.0, 0.0, 1.0])
    if turn is not None:
        cloud = PointCloud(cloud.points_input @ turn.T, source="turned room")
        up_input = turn @ up_input
    result = reconstruct(cloud)
    decision = decisions[-1]
    assert decision.candidate_frame is not None
    frame = decision.candidate_frame
    candidates = np.array([s * frame[a] for a in range(3) for s in (1, -1)])
    return result, decision, int(np.argmax(candidates @ up_input)), up_input


def test_doors_tell_the_floor_from_the_ceiling_in_an_empty_room(
    decisions: list[up_module.UpDecision],
) -> None:
    room = make_room("rectangular", 5, furniture="none", windows=0, doors=2)
    result, decision, truth, up_input = _decide(room, 5, decisions, ON_ITS_SIDE)
    openings = np.array(decision.cues["openings"])
    # The doors reach the floor: the flipped reading (floor at the ceiling) loses.
    assert openings[truth] == 0.0
    assert openings[truth ^ 1] < -0.5
    # Nothing else in an empty room tells the two apart.
    assert result.scene.frame.matrix[2] @ up_input > 0.999


def test_an_alcove_wall_is_not_a_table_top(decisions: list[up_module.UpDecision]) -> None:
    # Lying on its side, an alcove's back wall is a big flat surface about a
    # metre above the wall it faces: it must not read as furniture tops.
    room = make_room("alcove", 2, furniture="none", windows=0, doors=0)
    _, decision, truth, _ = _decide(room, 2, decisions)
    tops = np.array(decision.cues["tops"])
    horizontal = [k for k in range(6) if k // 2 != truth // 2]
    assert tops[horizontal].max() < 0.2
    assert decision.axis * 2 + (0 if decision.sign > 0 else 1) == truth


def test_a_stool_in_an_empty_room_is_weak_evidence(decisions: list[up_module.UpDecision]) -> None:
    # The contents cues count by how much there is: one stool's 0.09 m^2 top is
    # not the full "tops" a furnished room gives, and its side faces alone do
    # not make "support" certain.
    empty = make_room("rectangular", 7, furniture="none", windows=0, doors=0)
    x, y = (float(v) for v in np.mean(np.asarray(empty.footprint), axis=0))
    room = dataclasses.replace(
        empty, boxes=(Box((x - 0.15, y - 0.15, 0.0), (x + 0.15, y + 0.15, 0.45)),))
    _, decision, truth, _ = _decide(room, 7, decisions)
    tops = np.array(decision.cues["tops"])
    assert 0.0 < tops[truth] == tops.max() <= 0.3
    assert abs(decision.cues["support"][truth]) <= 0.5
