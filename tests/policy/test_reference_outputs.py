"""The policy's seeded losses, gradients, chunks and processor outputs on R^2, S^2 and the pose, against the digest
recorded before the package took its present layout (`reference_outputs.json`), to float32 tolerance."""

import json
from pathlib import Path

import pytest
from helpers.reference_outputs import digest, reference_outputs

RECORDED = Path(__file__).parent / "reference_outputs.json"


def test_outputs_equal_the_recorded_ones():
    expected = json.loads(RECORDED.read_text())
    actual = digest(reference_outputs())
    assert sorted(actual) == sorted(expected)
    for key, summary in expected.items():
        got = actual[key]
        assert got["shape"] == summary["shape"], key
        scale = max(1.0, summary["abs_sum"])
        assert got["sum"] == pytest.approx(summary["sum"], rel=1e-4, abs=1e-5 * scale), key
        assert got["abs_sum"] == pytest.approx(summary["abs_sum"], rel=1e-4, abs=1e-6), key
        assert got["first"] == pytest.approx(summary["first"], rel=1e-4, abs=1e-6), key
