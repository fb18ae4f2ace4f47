"""+sweep=blind's settings: the seed split and the nominals, refused before any work."""

import pytest

from pipeline.config import ConfigError, compose_app
from pipeline.diagnose.blind import RETIRED_SCORING_SEEDS, SCORING_SEED, TUNING_SEEDS
from pipeline.diagnosis_sweep import blind_nominals, run_blind_study


def test_the_default_blind_command_scores_both_nominals_on_the_scoring_seed(tmp_path):
    app = compose_app(["+sweep=blind"], tmp_path)
    assert app.seed == SCORING_SEED == 20261224 and SCORING_SEED not in TUNING_SEEDS
    assert SCORING_SEED not in RETIRED_SCORING_SEEDS
    assert blind_nominals(app) == ("linear", "boucwen")
    assert app.data.input_hold == "bandlimited" and app.diagnose.datasets >= 40
    one = compose_app(["+sweep=blind", "seed=3", "diagnose.blind_nominals=[boucwen]"], tmp_path)
    assert (one.seed, blind_nominals(one)) == (3, ("boucwen",))


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("diagnose.blind_nominals=[valve_linear]", "no blind truths for"),
        ("diagnose.blind_nominals=[linear,linear]", "repeats a nominal"),
        ("diagnose.candidates=[bw_exponent]", "no linear truth hides any of them"),
    ],
)
def test_a_blind_study_it_cannot_run_is_refused_before_anything_is_written(tmp_path, override, message):
    out = tmp_path / "out"
    app = compose_app(["+sweep=blind", "cluster=sync", override], out)
    with pytest.raises(ConfigError, match=message):
        run_blind_study(app)
    assert not out.exists()
