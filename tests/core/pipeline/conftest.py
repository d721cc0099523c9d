"""Synthetic inputs and their reconstructions, built once per session and shared.

``bench`` is not an installed package: the repository root goes on the path
(as in ``tests/bench/conftest.py``) so that the metrics can score the results.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from manhattan_mesh.core.inputs import DepthFrame, PointCloud  # noqa: E402
from manhattan_mesh.core.pipeline import reconstruct  # noqa: E402
from manhattan_mesh.core.scene import Reconstruction  # noqa: E402
from manhattan_mesh.core.synthetic import (  # noqa: E402
    QUICK_INTRINSICS,
    GroundTruth,
    Room,
    make_room,
    render_depth,
    sample_cloud,
)

#: Points of the whole-room test clouds: small enough for a fast run, big
#: enough that every wall is well sampled.
CLOUD_POINTS = 40_000
#: Seed of the test rooms (every one of these reconstructs correctly).
SEED = 3


@dataclass(frozen=True)
class Run:
    """A synthetic input, its ground truth, its room and the pipeline's result."""

    room: Room
    data: PointCloud | DepthFrame
    truth: GroundTruth
    rec: Reconstruction


class Runs:
    """Lazily built, memoised reconstructions of the test rooms."""

    def __init__(self) -> None:
        self._cache: dict[tuple[object, ...], Run] = {}

    def cloud(self, kind: str, seed: int = SEED, windows: int = 2) -> Run:
        """A whole-room cloud under a random pose, with windows and outliers behind them."""
        key = ("cloud", kind, seed, windows)
        if key not in self._cache:
            room = make_room(kind, seed, windows=windows)
            cloud, truth = sample_cloud(room, np.random.default_rng(seed),
                                        n_points=CLOUD_POINTS)
            self._cache[key] = Run(room, cloud, truth, reconstruct(cloud))
        return self._cache[key]

    def depth(self, kind: str, seed: int = SEED) -> Run:
        """A 320x240 Kinect-like frame from a random camera inside the room."""
        key = ("depth", kind, seed)
        if key not in self._cache:
            room = make_room(kind, seed)
            frame, truth = render_depth(room, np.random.default_rng(seed),
                                        intrinsics=QUICK_INTRINSICS)
            self._cache[key] = Run(room, frame, truth, reconstruct(frame))
        return self._cache[key]


@pytest.fixture(scope="session")
def runs() -> Runs:
    return Runs()
