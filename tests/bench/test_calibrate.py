"""The fit behind the objects' confidence map (bench/calibrate.py)."""

from __future__ import annotations

import numpy as np

from bench.calibrate import fit
from manhattan_mesh.core.pipeline.objects.constraints import CALIBRATION, EVIDENCE


def test_fit_recovers_a_known_logistic_map() -> None:
    rng = np.random.default_rng(0)
    evidence = np.column_stack([rng.uniform(0, 1, 20_000), rng.normal(3.0, 0.5, 20_000)])
    truth = rng.random(20_000) < 1 / (1 + np.exp(-(-4.0 + 5.0 * evidence[:, 0]
                                                    + 0.8 * evidence[:, 1])))
    w = fit(evidence, truth)
    np.testing.assert_allclose(w, [-4.0, 5.0, 0.8], atol=0.25)


def test_the_map_in_use_has_a_weight_per_kind_of_evidence() -> None:
    assert len(CALIBRATION) == 1 + len(EVIDENCE)
