"""Property-based checks of config validation: every bad value is refused, named; every good one
passes."""

import math
from pathlib import Path

import numpy as np
import pytest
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


@settings(max_examples=20, deadline=None)
@given(
    levels=st.lists(
        st.one_of(st.floats(min_value=-100, max_value=200, allow_nan=False), st.integers(-5, 100)),
        min_size=1,
        max_size=4,
    )
)
def test_noise_levels_are_refused_exactly_when_one_is_negative_or_two_repeat(levels):
    text = "[" + ",".join(repr(v) for v in levels) + "]"
    values = [float(v) for v in levels]
    negative = [v for v in values if v < 0]
    repeated = len(set(values)) < len(values)  # 1 and 1.0 are one level
    try:
        app = compose_app(["sweep=noise", f"sweep.studies.noise.levels={text}"], Path("."))
    except ConfigError as err:
        assert "sweep.studies.noise.levels" in str(err)
        assert ("NSR must be >= 0" in str(err) and negative) or ("repeats" in str(err) and repeated)
    else:
        assert not negative and not repeated
        assert np.allclose(app.sweep.studies[0].levels, values)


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


#: keys of each type, across the groups (model parameters, a sweep, the cluster, the diagnosis)
FLOAT_KEYS = ["de.F", "de.CR", "model.params.A.upper", "data.fs", "sweep.studies.noise.levels[0]"]
INT_KEYS = ["de.generations", "sweep.seeds", "cluster.n_workers", "data.n_samples", "diagnose.top_k"]
BOOL_KEYS = ["de.penalty", "model.params.m.free", "sweep.studies.identify.leave_one_out"]
SWEEP_OF = {"sweep": ["sweep=noise"], "diagnose": ["sweep=blind"]}


def _base(key: str) -> list[str]:
    if key.startswith("sweep.studies.identify"):
        return ["sweep=identify", "data.path=pyproject.toml"]
    return SWEEP_OF.get(key.split(".")[0], [])


def _override(key: str, text: str) -> str:
    if key.endswith("[0]"):  # a list element: the whole list with it
        return f"{key[:-3]}=[{text}]"
    return f"{key}={text}"


def _is_number(text: str) -> bool:
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False


words = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=8)


@settings(max_examples=40, deadline=None)
@given(key=st.sampled_from(FLOAT_KEYS + INT_KEYS), text=words)
def test_a_word_where_a_number_belongs_is_refused_naming_key_and_value(key, text):
    if _is_number(text) or text.lower() in ("true", "false", "null", "inf", "nan", "infinity"):
        return  # Hydra reads these as values of their own
    try:
        compose_app([*_base(key), _override(key, text)], Path("."))
    except ConfigError as err:
        assert str(err) == f"{key}={text!r} is not {'an integer' if key in INT_KEYS else 'a number'}"
    else:
        raise AssertionError(f"{key}={text} was accepted")


@settings(max_examples=30, deadline=None)
@given(
    key=st.sampled_from(BOOL_KEYS),
    text=st.one_of(words, st.integers(-3, 3).map(str), st.sampled_from(["true", "false", "yes", "on", "1"])),
)
def test_booleans_are_strict(key, text):
    try:
        app = compose_app([*_base(key), _override(key, text)], Path("."))
    except ConfigError as err:
        assert text not in ("true", "false")
        if text == "null":  # Hydra's None: refused as null, whatever the type
            assert str(err) == f"{key}=null: this setting cannot be null"
        else:
            assert str(err).startswith(f"{key}=") and str(err).endswith("is not a boolean (true or false)")
    else:
        assert text in ("true", "false")
        if key == "de.penalty":
            assert app.de.penalty is (text == "true")


@settings(max_examples=30, deadline=None)
@given(key=st.sampled_from(INT_KEYS), value=st.integers(-3, 30))
def test_integers_are_accepted_exactly_when_in_range(key, value):
    lowest = {"data.n_samples": 10, "de.generations": 0}.get(key, 1)
    try:
        app = compose_app([*_base(key), f"{key}={value}"], Path("."))
    except ConfigError as err:
        assert value < lowest and str(err).startswith(key), str(err)
    else:
        assert value >= lowest
        section, name = key.split(".")
        got = {"sweep": lambda: app.sweep.studies[0].seeds}.get(
            section, lambda: getattr(getattr(app, section), name)
        )()
        assert got == value


def test_a_study_keeps_its_de_settings_the_command_line_does_not_name(tmp_path):
    # rc_column's study sets pop_size 60 and generations 1500; `de.polish=true` must change polish alone
    # (it used to drop the study's whole DE patch, so a polished fit ran the default 30 x 200)
    rc = ["+sweep=rc_column", f"data.path={tmp_path}"]
    study = compose_app([*rc, "de.polish=true", "de.F=0.6"], Path(".")).sweep.studies[0]
    assert (study.de.pop_size, study.de.generations, study.de.polish, study.de.F) == (60, 1500, True, 0.6)
    alone = compose_app(rc, Path(".")).sweep.studies[0]
    assert (alone.de.pop_size, alone.de.generations, alone.de.polish) == (60, 1500, False)
    preset = compose_app([*rc, "de=paper"], Path(".")).sweep.studies[0]
    paper = compose_app(["+sweep=noise", "de=paper"], Path(".")).de
    assert (preset.de.pop_size, preset.de.generations) == (paper.pop_size, paper.generations) != (60, 1500)


#: one key of each type that must hold a value
NULL_KEYS = ["de.penalty", "de.generations", "de.F", "de.strategy", "model.params.m.free"]


@pytest.mark.parametrize("key", NULL_KEYS)
def test_null_for_a_setting_that_needs_a_value_is_refused_naming_it(key):
    with pytest.raises(ConfigError) as err:
        compose_app(["+sweep=noise", f"{key}=null"], Path("."))
    assert str(err.value) == f"{key}=null: this setting cannot be null"
