"""What curriculum learners share (learners/curriculum.py): the FIFO sample buffer."""

from __future__ import annotations

import numpy as np

from ladips.learners.curriculum import SampleBuffer


def test_the_buffer_keeps_the_newest_samples_in_order():
    buffer = SampleBuffer.empty(2, 3)
    assert buffer.n == 0 and buffer.contexts.shape == (0, 2) and buffer.thetas.shape == (0, 3)
    for start in (0, 4, 8):
        rows = np.arange(start, start + 4, dtype=float)
        buffer.push(np.stack([rows, rows], 1), np.stack([rows] * 3, 1), -rows, capacity=6)
    assert buffer.n == 6
    np.testing.assert_array_equal(buffer.rewards, -np.arange(6.0, 12.0))
    np.testing.assert_array_equal(buffer.contexts[:, 0], np.arange(6.0, 12.0))
    np.testing.assert_array_equal(buffer.thetas[:, 2], np.arange(6.0, 12.0))
