"""Figures: the residual analysis against a slow reference and its null distribution, and every
figure of every kind of store labelled with units, legible (no overlapping tick labels) and built
from the runs the tables name."""

import itertools

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from pipeline.plots import figures, frf_name, residual_correlations, residual_figure
from pipeline.results import open_results

from .tiny_stores import FAST_DE, KINDS, tiny_store


def slow_correlations(u, e, max_lag):
    """Textbook sums, one lag at a time."""
    u, e = u - u.mean(), e - e.mean()
    n = len(e)
    auto = [sum(e[t] * e[t + k] for t in range(n - k)) / sum(e * e) for k in range(max_lag + 1)]
    cross = []
    for k in range(-max_lag, max_lag + 1):
        pairs = [(t, t + k) for t in range(n) if 0 <= t + k < n]
        cross.append(sum(u[a] * e[b] for a, b in pairs) / np.sqrt(sum(u * u) * sum(e * e)))
    return np.array(auto), np.array(cross)


def ar1(n, phi, rng):
    x = np.zeros(n)
    w = rng.standard_normal(n)
    for t in range(1, n):
        x[t] = phi * x[t - 1] + w[t]
    return x


def test_residual_correlations_match_the_textbook_sums():
    rng = np.random.default_rng(3)
    u, e = rng.standard_normal(300) + 0.5, ar1(300, 0.6, rng)
    r = residual_correlations(u, e, max_lag=7)
    auto, cross = slow_correlations(u, e, 7)
    np.testing.assert_allclose(r["auto"], auto, rtol=1e-12)
    np.testing.assert_allclose(r["cross"], cross, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(r["cross_lags"], np.arange(-7, 8))
    np.testing.assert_allclose(r["auto_bound"], 2.5758293 / np.sqrt(300), rtol=1e-6)


def test_the_bounds_hold_their_confidence_under_the_null_and_catch_what_they_should():
    rng = np.random.default_rng(5)
    n, reps, phi = 1000, 200, 0.8
    outside_auto, outside_cross = [], []
    for _ in range(reps):
        u = ar1(n, phi, rng)  # a coloured input: the cross bound must widen, sqrt(P) > 1
        r_white = residual_correlations(u, rng.standard_normal(n), max_lag=20, confidence=0.95)
        outside_auto.append(np.abs(r_white["auto"][1:]) > r_white["auto_bound"])
        r_col = residual_correlations(u, ar1(n, phi, rng), max_lag=20, confidence=0.95)
        outside_cross.append(np.abs(r_col["cross"]) > r_col["cross_bound"])
    # 5 % of lags outside under the null, for the white residual and for a coloured one independent of
    # a coloured input (there P = (1 + phi^2) / (1 - phi^2) = 4.6, so the bound is 2.1x wider)
    assert 0.035 < np.mean(outside_auto) < 0.065
    assert 0.03 < np.mean(outside_cross) < 0.07
    np.testing.assert_allclose(
        r_col["cross_bound"] * np.sqrt(n) / 1.96, np.sqrt((1 + phi**2) / (1 - phi**2)), rtol=0.25
    )
    # a residual that follows the input 3 samples late, and one with memory, are caught
    u = rng.standard_normal(2000)
    late = np.roll(u, 3) + 0.5 * rng.standard_normal(2000)
    r = residual_correlations(u, late, max_lag=10)
    assert (
        r["cross_lags"][np.argmax(np.abs(r["cross"]))] == 3
        and np.abs(r["cross"]).max() > 5 * r["cross_bound"]
    )
    r = residual_correlations(u, ar1(2000, 0.7, rng), max_lag=10)
    np.testing.assert_allclose(r["auto"][1], 0.7, atol=0.05)


def test_residual_figure_draws_one_column_per_record():
    rng = np.random.default_rng(0)
    fig = residual_figure(
        {
            "a": (rng.standard_normal(200), rng.standard_normal(200)),
            "b": (np.ones(5), np.array([1, np.nan, 0, 0, 0.0])),
        },
        title="t",
    )
    axes = fig.axes
    assert len(axes) == 4
    assert "autocorrelation" in axes[0].get_ylabel() and "cross-correlation" in axes[2].get_ylabel()
    assert any("not finite" in t.get_text() for t in axes[1].texts)


def tick_overlaps(fig) -> list[str]:
    """Pairs of tick labels of one axis that overlap once drawn."""
    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    bad = []
    for ax in fig.axes:
        if not ax.get_visible() or not ax.axison:
            continue
        for axis in (ax.xaxis, ax.yaxis):
            boxes = [
                t.get_window_extent(renderer)
                for t in axis.get_ticklabels()
                if t.get_visible() and t.get_text()
            ]
            for a, b in itertools.pairwise(boxes):
                if a.overlaps(b):
                    bad.append(f"{ax.get_title()!r} {axis.axis_name}")
    return bad


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_every_figure_has_units_on_its_axes_and_legible_ticks(kind, tmp_path_factory):
    ds = open_results(tiny_store(kind, tmp_path_factory))
    made = dict(figures(ds))
    assert made
    for name, fig in made.items():
        for ax in fig.axes:
            if not ax.axison:
                continue
            for label in (ax.get_xlabel(), ax.get_ylabel()):
                # a label says its unit, "(-)" when there is none; "units not recorded" never for these stores
                assert (
                    not label
                    or ("(" in label and "not recorded" not in label)
                    or label in ("generation", "stage")
                ), (name, label)
        assert not tick_overlaps(fig), (name, tick_overlaps(fig))
    if kind in ("identify", "diagnose"):
        assert {n.split("_", 1)[1] for n in made} >= {"overlay", "frf", "residuals"}
        frf = made[f"{ds.study.values[0]}_frf"]
        assert "receptance" in frf.get_suptitle() and frf.axes[0].get_ylabel() == "|H1| (m / N)"
    if kind == "experimental":
        assert frf_name(ds) == "transmissibility" and made["linear_frf"].axes[0].get_ylabel() == "|H1| (-)"
        assert "boucwen_hysteresis" in made
    if kind == "noise":
        overlay = made["noise_output_overlay"]
        assert overlay.axes[0].get_ylabel() == "displacement (m)" and "s record" in overlay.get_suptitle()
        scatter = made["noise_output_scatter"]
        assert scatter.axes[0].get_xlabel() == "NSR (%)" and scatter.axes[0].get_ylabel() == "m (kg)"
        assert "reference" in [t.get_text() for t in scatter.axes[0].get_legend().get_texts()]
        ref, fit = made["noise_output_hysteresis"].axes[0].get_lines()[:2]
        assert ref.get_label() == "reference" and fit.get_label() == "identified"
        assert ref.get_linewidth() >= 2 * fit.get_linewidth() and ref.get_linestyle() != fit.get_linestyle()


@pytest.mark.slow
def test_figures_draw_the_runs_the_tables_name(tmp_path_factory):
    from pipeline.tables import build_tables

    ds = open_results(tiny_store("identify", tmp_path_factory))
    table = build_tables(ds)["identify_fits"]
    fig = dict(figures(ds))["identify_overlay"]
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[0] == "fit all on low (own)" and len(titles) == len(table) * ds.sizes["experiment"]
    # the model line is the prediction of the table's lowest-cost vector
    from pipeline.models import get_model

    est = table.loc["all", ["m", "c", "k"]].to_numpy(float)
    u = ds.data_input.sel(experiment="low").values
    pred = get_model("linear").simulate(est, u, float(ds.attrs["dt"]))
    x, y = fig.axes[0].get_lines()[1].get_data()
    start = round(x[0] / float(ds.attrs["dt"]))
    np.testing.assert_allclose(y, pred[start : start + len(y)], rtol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("input_kind", ["displacement", "velocity"])
def test_damper_loops_of_a_motion_driven_fit(input_kind, tmp_path):
    """Force-displacement and force-velocity loops, measured and model, with units on every axis;
    the model line is the table's lowest-cost vector simulated on the record."""
    from pipeline.config import compose_app
    from pipeline.data import make_dataset, save
    from pipeline.models import get_model
    from pipeline.models.inputs import channel_inputs
    from pipeline.sweep import run
    from pipeline.tables import build_tables

    model = get_model("boucwen_damper")
    true = np.array([2.0, 1.0, 0.0, 300.0, 1.0, 5.0, 50.0, 2.0])
    dt, t = 0.005, np.arange(400) * 0.005
    inputs, outputs = {}, {}
    for label, amp in (("small", 0.5), ("large", 1.5)):
        x = amp * np.sin(2 * np.pi * 1.5 * t)
        u = x if input_kind == "displacement" else np.gradient(x, dt)
        inputs[label] = u
        outputs[label] = model.simulate(true, u, dt, input_kind=input_kind, output_kind="force")
    unit = "cm" if input_kind == "displacement" else "cm/s"
    ds = make_dataset(
        inputs, outputs, 1 / dt, input_kind, "force", attrs={"input_units": unit, "output_units": "N"}
    )
    path = save(ds, tmp_path / "damper.nc")
    overrides = ["+sweep=identify", "model=boucwen_damper", "sweep.seeds=1", f"data.path={path}", *FAST_DE]
    run(compose_app(overrides, tmp_path / "out"), progress=False)
    store = open_results(tmp_path / "out")
    made = dict(figures(store))
    fig = made["identify_loops"]
    assert "force loops, measured and model" in fig.get_suptitle()
    labels = {(ax.get_xlabel(), ax.get_ylabel()) for ax in fig.axes if ax.axison}
    assert labels == {("displacement (cm)", "force (N)"), ("velocity (cm/s)", "force (N)")}
    # rows: the fits of the table; the first panel is fit "all" on its first own experiment
    table = build_tables(store)["identify_fits"]
    assert len(fig.axes) == len(table) * 4
    assert fig.axes[0].get_title() == "fit all: small (own)"
    measured, fitted = fig.axes[0].get_lines()[:2]
    assert (measured.get_label(), fitted.get_label()) == ("measured", "model")
    best = table.loc["all", list(model.param_names)].to_numpy(float)
    pred = model.simulate(best, inputs["small"], dt, input_kind=input_kind, output_kind="force")
    np.testing.assert_allclose(fitted.get_ydata(), pred, rtol=1e-12)
    disp = inputs["small"] if input_kind == "displacement" else None
    if disp is None:
        disp = channel_inputs(inputs["small"], dt, 1, "zoh", operation="integral")[0]
    np.testing.assert_allclose(fitted.get_xdata(), disp, rtol=1e-12)


@pytest.mark.slow
def test_a_quasi_static_fit_is_drawn_against_the_load_step_over_the_whole_record(tmp_path):
    """A rate-independent model on a record whose time counts load steps (fs = 1): the overlay shows
    the whole record against the step (the table's lowest-cost vector simulated on it), the residual
    lags count steps, and no frequency response is drawn (a spectrum over load steps means nothing)."""
    from pipeline.config import compose_app, model_config
    from pipeline.data import make_dataset, save
    from pipeline.models import get_model
    from pipeline.sweep import run
    from pipeline.tables import build_tables

    model = get_model("bwbn")
    reference = np.array(model_config("bwbn").reference)
    steps = np.arange(240)
    ramp = steps / steps[-1] + 0.3
    x = {lab: a * ramp * np.sin(2 * np.pi * steps / 60) for lab, a in (("small", 0.01), ("large", 0.02))}
    sim = dict(input_kind="displacement", output_kind="force", hold="linear")
    y = {lab: model.simulate(reference, xe, 1.0, **sim) for lab, xe in x.items()}
    ds = make_dataset(x, y, 1.0, "displacement", "force", attrs={"time_base": "load steps"})
    path = save(ds, tmp_path / "cyclic.nc")
    overrides = [
        "+sweep=identify",
        "model=bwbn",
        "sweep.seeds=1",
        f"data.path={path}",
        "data.input_hold=linear",
    ]
    run(compose_app([*overrides, *FAST_DE], tmp_path / "out"), progress=False)
    store = open_results(tmp_path / "out")
    made = dict(figures(store))
    assert "identify_frf" not in made and {"identify_overlay", "identify_residuals"} <= set(made)
    ax = made["identify_overlay"].axes[0]
    assert ax.get_xlabel() == "" and made["identify_overlay"].axes[-1].get_xlabel() == "load step (-)"
    assert ax.get_title() == "fit all on small (own)"
    measured, fitted = ax.get_lines()[:2]
    np.testing.assert_array_equal(measured.get_xdata(), steps)  # the whole record
    best = build_tables(store)["identify_fits"].loc["all", list(model.param_names)].to_numpy(float)
    np.testing.assert_allclose(fitted.get_ydata(), model.simulate(best, x["small"], 1.0, **sim), rtol=1e-12)
    assert made["identify_residuals"].axes[-1].get_xlabel() == "lag (load steps)"


@pytest.mark.slow
def test_a_score_window_is_drawn_over_its_scored_samples_simulated_from_the_record_start(tmp_path):
    """An experiment that is a score window (the Keio ``validation``: the whole record weighted 0
    on its first part) is drawn over the samples its score reads, never over the part the fit was
    trained on, with the model simulated from the record's start."""
    from pipeline.config import compose_app
    from pipeline.data import make_dataset, save
    from pipeline.models import get_model
    from pipeline.sweep import run
    from pipeline.tables import build_tables

    model = get_model("boucwen_damper")
    true = np.array([2.0, 1.0, 0.0, 300.0, 1.0, 5.0, 50.0, 2.0])
    dt, n, cut = 0.005, 1200, 700
    t = np.arange(n) * dt
    v = np.gradient(np.sin(2 * np.pi * 1.5 * t) * (1.0 + 0.5 * np.sin(2 * np.pi * 0.2 * t)), dt)
    y = model.simulate(true, v, dt, input_kind="velocity")
    w = np.r_[np.zeros(cut), np.ones(n - cut)]
    ds = make_dataset(
        {"estimation": v[:cut], "validation": v},
        {"estimation": y[:cut], "validation": y},
        1 / dt,
        "velocity",
        "force",
        weights={"validation": w},
        attrs={"input_units": "cm/s", "output_units": "N"},
    )
    path = save(ds, tmp_path / "window.nc")
    overrides = ["+sweep=identify", "model=boucwen_damper", "sweep.seeds=1", f"data.path={path}", *FAST_DE]
    run(compose_app(overrides, tmp_path / "out"), progress=False)
    store = open_results(tmp_path / "out")
    made = dict(figures(store))
    best = build_tables(store)["identify_fits"].loc["without_validation", list(model.param_names)]
    pred = model.simulate(best.to_numpy(float), v, dt, input_kind="velocity")  # from the record's start
    overlay = {ax.get_title(): ax for ax in made["identify_overlay"].axes}
    measured, fitted = overlay["fit without_validation on validation (cross)"].get_lines()[:2]
    steps = np.rint(fitted.get_xdata() / dt).astype(int)
    assert steps[0] >= cut and steps[-1] < n  # inside the scored part
    np.testing.assert_allclose(fitted.get_ydata(), pred[steps], rtol=1e-12)
    np.testing.assert_allclose(measured.get_ydata(), y[steps], rtol=1e-12)
    assert "validation: t = " in made["identify_overlay"].get_suptitle()
    title = "fit without_validation: validation (held out)"
    held = [ax for ax in made["identify_loops"].axes if ax.axison and ax.get_title() == title]
    assert len(held) == 2  # force-displacement and force-velocity
    force = held[1].get_lines()[1].get_ydata()
    i0 = int(np.flatnonzero(np.isclose(pred, force[0], rtol=0, atol=1e-12))[0])
    assert i0 >= cut
    np.testing.assert_allclose(force, pred[i0 : i0 + force.size], rtol=1e-12)
    np.testing.assert_allclose(held[1].get_lines()[1].get_xdata(), v[i0 : i0 + force.size], rtol=1e-12)


@pytest.mark.slow
def test_a_voltage_driven_fit_is_drawn_from_the_dataset_file_and_not_without_it(tmp_path):
    """The store keeps no voltage channel: the fit figures read it from the dataset file (once per
    figure build) and draw the model with it; with the file gone they draw no model line rather
    than one simulated without its voltage."""
    import shutil

    from pipeline.config import compose_app, model_config
    from pipeline.data import make_dataset, save
    from pipeline.models import get_model
    from pipeline.sweep import run
    from pipeline.tables import build_tables

    model = get_model("spencer_damper")
    true = np.array(model_config("spencer_damper").reference)
    dt, t = 0.002, np.arange(600) * 0.002
    x = 0.5 * np.sin(2 * np.pi * 2.0 * t)
    volts = 1.0 + 0.5 * np.sin(2 * np.pi * 0.7 * t)
    y = model.simulate(true, x, dt, input_kind="displacement", channels={"voltage": volts})
    ds = make_dataset(
        {"a": x[:300], "b": x}, {"a": y[:300], "b": y}, 1 / dt, "displacement", "force",
        channels={"voltage": {"a": volts[:300], "b": volts}},
        attrs={"input_units": "cm", "output_units": "N"},
    )  # fmt: skip
    data_path = save(ds, tmp_path / "volts.nc")
    overrides = ["+sweep=identify", "model=spencer_damper", "sweep.seeds=1", f"data.path={data_path}"]
    overrides += FAST_DE
    run(compose_app(overrides, tmp_path / "out"), progress=False)
    store = open_results(tmp_path / "out")
    best = build_tables(store)["identify_fits"].loc["all", list(model.param_names)].to_numpy(float)
    pred = model.simulate(best, x, dt, input_kind="displacement", channels={"voltage": volts})
    made = dict(figures(store))
    ax = next(a for a in made["identify_overlay"].axes if a.get_title() == "fit all on b (own)")
    fitted = ax.get_lines()[1]
    steps = np.rint(fitted.get_xdata() / dt).astype(int)
    np.testing.assert_allclose(fitted.get_ydata(), pred[steps], rtol=1e-12)
    loops = made["identify_loops"]
    assert not any("lacks" in txt.get_text() for a in loops.axes for txt in a.texts)
    shutil.rmtree(data_path) if data_path.is_dir() else data_path.unlink()
    gone = dict(figures(open_results(tmp_path / "out")))
    ax = next(a for a in gone["identify_overlay"].axes if a.get_title() == "fit all on b (own)")
    assert [line.get_label() for line in ax.get_lines()][:1] == ["measured"]
    assert not np.isfinite(ax.get_lines()[1].get_ydata()).any()  # no model without its voltage
    assert any("lacks" in txt.get_text() for a in gone["identify_loops"].axes for txt in a.texts)
