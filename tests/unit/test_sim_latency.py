"""The sim's turn-latency figures: percentiles over all turns and split by position."""

import numpy as np
import pytest

from swarm_sim.sim_node import latency_percentiles


def test_latency_is_split_into_first_and_later_turns_of_a_step():
    lat = np.array([10.0, 1.0, 2.0, 12.0, 3.0, 4.0])
    first = np.array([True, False, False, True, False, False])
    out = latency_percentiles(lat, first)
    assert out['p50'] == pytest.approx(3.5)
    assert out['first_of_step']['p50'] == pytest.approx(11.0)
    assert out['later_in_step']['p50'] == pytest.approx(2.5)
    assert out['later_in_step']['p99'] == pytest.approx(np.percentile([1, 2, 3, 4], 99))


def test_no_turns_give_none_not_an_error():
    out = latency_percentiles(np.zeros(0), np.zeros(0, dtype=bool))
    assert out['p50'] is None and out['first_of_step']['p99'] is None
