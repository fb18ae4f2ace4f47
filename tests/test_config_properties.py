"""Property-based checks of config validation: every bad value is refused, named; every good one
passes."""

from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.config import ConfigError, compose_app

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=15, deadline=None)
@given(lower=finite, upper=finite, name=st.sampled_from(["m", "c", "alpha", "beta", "A"]))
def test_bounds_are_refused_exactly_when_lower_is_not_below_upper(lower, upper, name):
    overrides = [
        "+sweep=noise",
        f"model.params.{name}.lower={lower!r}",
        f"model.params.{name}.upper={upper!r}",
    ]
    try:
        app = compose_app(overrides, Path("."))
    except ConfigError as err:
        assert not lower < upper
        assert f"model.params.{name}" in str(err) and "lower" in str(err)
    else:
        assert lower < upper
        i = app.model.param_names.index(name)
        assert (app.model.lower[i], app.model.upper[i]) == (lower, upper)


@settings(max_examples=15, deadline=None)
@given(levels=st.lists(st.floats(min_value=-100, max_value=200, allow_nan=False), min_size=1, max_size=4))
def test_noise_levels_are_refused_exactly_when_one_is_negative(levels):
    text = "[" + ",".join(repr(v) for v in levels) + "]"
    try:
        app = compose_app(["+sweep=noise", f"sweep.studies.noise.levels={text}"], Path("."))
    except ConfigError as err:
        bad = [v for v in levels if v < 0]
        assert bad and "NSR must be >= 0" in str(err)
    else:
        assert all(v >= 0 for v in levels)
        assert np.allclose(app.sweep.studies[0].levels, levels)


@settings(max_examples=15, deadline=None)
@given(pop=st.integers(min_value=-2, max_value=12), strategy=st.sampled_from(["rand1bin", "best1bin", "jde"]))
def test_population_too_small_for_the_strategy_is_refused(pop, strategy):
    need = {"rand1bin": 4, "best1bin": 3, "jde": 4}[strategy]
    try:
        compose_app(["+sweep=noise", f"de.pop_size={pop}", f"de.strategy={strategy}"], Path("."))
    except ConfigError as err:
        assert pop < need and f"de.pop_size={pop}" in str(err)
    else:
        assert pop >= need
