"""Sampling from pi*: argmax and seeded random draws."""

import numpy as np

from fepilot.core import argmax_index, sample_index


def test_argmax_batched():
    lp = np.log(np.array([[0.1, 0.7, 0.2], [0.5, 0.2, 0.3]]))
    np.testing.assert_array_equal(argmax_index(lp), [1, 0])


def test_random_sampling_matches_probabilities_and_is_seeded():
    p = np.array([0.1, 0.6, 0.3])
    draws = sample_index(np.log(p), np.random.default_rng(7), size=200_000)
    freq = np.bincount(draws, minlength=3) / draws.size
    np.testing.assert_allclose(freq, p, atol=0.005)
    again = sample_index(np.log(p), np.random.default_rng(7), size=200_000)
    np.testing.assert_array_equal(draws, again)


def test_zero_probability_action_never_drawn():
    p = np.array([0.5, 0.0, 0.5])
    with np.errstate(divide="ignore"):
        draws = sample_index(np.log(p), np.random.default_rng(0), size=10_000)
    assert not np.any(draws == 1)
