"""A search box from the data, for a record whose units the model files' boxes do not fit.

The boxes of ``conf/model/*.yaml`` are the paper's (one order of magnitude either side of its
reference system, in N, m, s). A record in volts, millimetres or kN needs other boxes; a user who
sets none gets one from the record itself:

1. **Linear scales** (:func:`linear_scales`). For a force-driven record (``input_kind`` force;
   base-excited records likewise with the base acceleration as the input), the frequency response
   from input to output is estimated by Welch-averaged spectra, the H1 estimate
   :math:`H_1(\\omega) = S_{uy}(\\omega) / S_{uu}(\\omega)` (Hann windows, 50 % overlap, pooled over
   the experiments; unbiased by output noise, which is uncorrelated with the input), and turned into
   a receptance :math:`H_x = H_1 / (i\\omega)^p` for a displacement (p = 0), velocity (1) or
   acceleration (2) output. The derivatives are thus exact multiplications by :math:`i\\omega` on
   each line, never finite differences of noisy samples. The linear model
   :math:`m x'' + c x' + k x = f`, :math:`H_x = 1 / D`, :math:`D = k - m\\omega^2 + i c\\omega`, is
   fitted by Levy's linearised least squares,

   .. math:: \\min_{m, c, k} \\sum_j \\gamma_j^2 \\, |1 - H_x(\\omega_j) D(\\omega_j)|^2,

   over the lines where the input has power (at least :data:`POWER_FLOOR` of its peak density)
   below :data:`MAX_BAND` of the Nyquist frequency (above it the sampled response is aliased),
   weighted by the coherence :math:`\\gamma_j^2` (lines where noise dominates count little), after
   dividing out the input hold's response (:func:`hold_response`). A resonance narrower than the
   Welch resolution (``fs`` over the segment, :func:`_segment`) reads as more damped. The RMS
   displacement ``x_rms`` is the record's own for a displacement output, else the fitted
   receptance's :math:`\\int |H_x|^2 S_{uu}\\,df`. For a motion-driven record with a force output
   (a damper), the scales are the force, displacement and velocity RMS values and the
   least-squares fit :math:`F \\approx c v + k x + b` (velocity or displacement derived from the
   input in the frequency domain).
2. **A box per family** (:func:`data_box`), a factor :data:`FACTOR` either side of each scale
   (the paper's own order of magnitude), searched on the log scale where the box is of one sign:
   ``m, c, k`` of ``linear``; ``m, c`` and ``A = k`` of ``boucwen``, whose ``alpha`` and ``-beta``
   scale as :math:`G / (k\\,x_{rms}^2)` with :data:`G_REF` the dimensionless
   :math:`\\alpha A x_{rms}^2` of the paper's system (its box is recovered on its record);
   ``boucwen_general`` as ``boucwen``, plus a symmetric ``k3`` box (the cubic force at ``x_rms``
   up to :data:`FACTOR` times the linear one) and ``k`` (the stiffness when ``A`` is fixed at 0,
   else a parallel spring in ``[-FACTOR k, FACTOR k]``); ``valve_linear`` from the same fit of the
   relative motion (eq. 18, :math:`P_3 = -1/m`, :math:`P_2 = k/m`, :math:`P_1 = c/m`); the dampers
   ``boucwen_damper`` and ``dahl`` from the force, displacement and velocity scales (the damper's
   ``beta`` on a symmetric linear box: Wen's loop takes either sign while ``|beta| <= gamma``), and
   ``viscous_damper`` (``F = c0 v + k0 x + f0``) likewise, its ``f0`` box holding the fit's offset.
   Parameters
   not listed (exponents, shape factors, the other families' parameters) keep the model file's box.
3. **Explicit bounds win** (:func:`resolve`): a parameter whose ``lower`` or ``upper`` was set on the
   command line or by a sweep file keeps it; ``data.box=model`` keeps every model file's box.

Only measured records (``data.kind=file``) get a data box: the simulated studies are the paper's,
in its units. The diagnosis derives its box from its training experiments only (the held-out
experiment is not looked at) and searches it linearly, as it does the paper's box.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import xarray as xr

from pipeline.data import records as data_records

log = logging.getLogger(__name__)

#: the box spans this factor either side of each scale (the paper's order of magnitude)
FACTOR = 10.0
#: lines whose input density is below this share of its peak are left out of the fit
POWER_FLOOR = 1e-3
#: lines above this fraction of the Nyquist frequency are left out: there the sampled response
#: folds in the response beyond Nyquist (aliasing), which a continuous model's receptance lacks
MAX_BAND = 0.5
#: alpha A x_rms^2 of the paper's system (eq. 11, alpha 1.5, A 6680) under its Gaussian force of
#: RMS 9.92 N at 250 Hz: 0.015-0.022 over the seeds 0-3 of 2500 samples
G_REF = 0.017
#: where a box comes from: the record (:func:`data_box`), the user (command line or sweep file), or
#: the model file (no data box for the parameter or the record)
SOURCES = ("data", "user", "model")


@dataclass(frozen=True)
class LinearScales:
    """Scales of a record (:func:`linear_scales`): the linear fit and the signals' sizes.

    ``m, c, k`` are the coefficients of :math:`m x'' + c x' + k x = f` (force-driven: the fitted
    dynamic stiffness; motion-driven: ``m = 0`` and ``F = c v + k x + b``), in the record's units.
    """

    m: float
    c: float
    k: float
    x_rms: float
    v_rms: float
    f_rms: float
    #: "frf" (force- or base-driven, Levy fit) or "force" (motion in, force out)
    method: str
    #: the force offset ``b`` of the motion-driven fit (0 for a force-driven record)
    f0: float = 0.0


def _segment(n: int) -> int:
    """Welch segment: the power of two at most N / 4 (7 half-overlapping segments at least: a
    resonance's bandwidth needs the resolution more than the spectra need averaging, since the
    coherence weights the noisy lines down), between 64 and 8192 samples, at most N."""
    return int(min(n, np.clip(2 ** np.floor(np.log2(max(n // 4, 64))), 64, 8192)))


def _spectra(recs: Sequence[tuple[np.ndarray, np.ndarray]], fs: float):
    """Cross and auto densities of input and output pooled over records (each weighted by its
    length), on one frequency grid (the shortest record's segment)."""
    from scipy import signal  # here: importing it costs the command line about 1 s before any check

    nperseg = min(_segment(u.size) for u, _ in recs)
    suu = syy = suy = 0.0
    for u, y in recs:
        kw = dict(fs=fs, nperseg=nperseg, detrend="constant")
        f, puu = signal.welch(u, **kw)
        _, pyy = signal.welch(y, **kw)
        _, puy = signal.csd(u, y, **kw)
        suu, syy, suy = suu + u.size * puu, syy + u.size * pyy, suy + u.size * puy
    return f, suu, syy, suy


def _levy(omega: np.ndarray, h: np.ndarray, w: np.ndarray) -> tuple[float, float, float]:
    """``(m, c, k)`` minimising ``sum w |1 - h (k - m w^2 + i c w)|^2`` (columns scaled first)."""
    a = np.column_stack([-(omega**2) * h, 1j * omega * h, h])
    sw = np.sqrt(w)
    big = np.vstack([a.real * sw[:, None], a.imag * sw[:, None]])
    rhs = np.concatenate([sw, np.zeros_like(sw)])
    norm = np.linalg.norm(big, axis=0)
    norm[norm == 0] = 1.0
    theta, *_ = np.linalg.lstsq(big / norm, rhs, rcond=None)
    m, c, k = theta / norm
    return float(m), float(c), float(k)


def _derive(x: np.ndarray, fs: float, power: int) -> np.ndarray:
    """``x`` differentiated (power > 0) or integrated (power < 0) ``|power|`` times on each FFT line
    (the mean line set to zero)."""
    n = x.size
    w = 2 * np.pi * np.fft.rfftfreq(n, 1.0 / fs)
    spec = np.fft.rfft(x - x.mean())
    iw = 1j * w
    with np.errstate(divide="ignore", invalid="ignore"):
        spec = spec * iw**power
    spec[0] = 0.0
    return np.fft.irfft(spec, n)


def hold_response(omega: np.ndarray, dt: float, hold: str) -> np.ndarray:
    """Frequency response of an input hold, from the samples to the continuous input a model sees
    (baseband): zero-order :math:`\\mathrm{sinc}(\\omega\\,dt/2)\\,e^{-i\\omega dt/2}` (the held
    input lags half a sample), linear interpolation :math:`\\mathrm{sinc}^2(\\omega\\,dt/2)`
    (centred, no lag), band-limited 1."""
    s = np.sinc(omega * dt / (2 * np.pi))  # numpy's sinc is sin(pi x) / (pi x)
    if hold == "zoh":
        return s * np.exp(-0.5j * omega * dt)
    if hold == "linear":
        return s**2
    return np.ones_like(omega, dtype=complex)


def linear_scales(
    recs: Sequence[tuple[np.ndarray, np.ndarray]],
    fs: float,
    input_kind: str,
    output_kind: str,
    hold: str = "zoh",
) -> LinearScales:
    """The linear scales of records ``[(u, y), ...]`` (module docstring, step 1). The estimated
    response is divided by the input hold's (:func:`hold_response`), so that the fit is of the
    continuous model the kernels integrate: a zero-order hold delays the input by half a sample,
    which a Levy fit would otherwise read as a damping error of about ``k dt / 2``.

    Raises
    ------
    ValueError
        when the fit gives no usable scale (a non-positive mass or stiffness, no excited line),
        naming the estimate: set the bounds by hand then.
    """
    if input_kind in ("force", "base_acceleration"):
        p = {"displacement": 0, "velocity": 1, "acceleration": 2}.get(output_kind)
        if p is None:
            raise ValueError(f"no data box for output_kind={output_kind!r} of a {input_kind} input")
        f, suu, syy, suy = _spectra(recs, fs)
        omega = 2 * np.pi * f
        sel = (f > 0) & (f <= MAX_BAND * fs / 2) & (suu >= POWER_FLOOR * suu.max())
        if sel.sum() < 3:
            raise ValueError("the input has power on fewer than 3 lines: no linear fit for a data box")
        with np.errstate(divide="ignore", invalid="ignore"):
            coh = np.abs(suy) ** 2 / (suu * syy)
        h = (suy / suu)[sel] / (1j * omega[sel]) ** p / hold_response(omega[sel], 1.0 / fs, hold)
        m, c, k = _levy(omega[sel], h, np.nan_to_num(coh[sel]))
        if output_kind == "displacement":
            x_rms = float(np.sqrt(np.mean(np.concatenate([y - y.mean() for _, y in recs]) ** 2)))
        else:
            d = k - m * omega[sel] ** 2 + 1j * c * omega[sel]
            df = f[1] - f[0]
            total = sum(u.size for u, _ in recs)
            x_rms = float(np.sqrt(np.sum(suu[sel] / total / np.abs(d) ** 2) * df))
        f_rms = float(np.sqrt(np.mean(np.concatenate([u - u.mean() for u, _ in recs]) ** 2)))
        v_rms = x_rms * float(np.sqrt(abs(k / m))) if m != 0 else float("nan")
        return LinearScales(m, c, k, x_rms, v_rms, f_rms, "frf")
    if output_kind != "force":
        raise ValueError(f"no data box for input_kind={input_kind!r} with output_kind={output_kind!r}")
    xs, vs, fo = [], [], []
    for u, y in recs:
        x = u if input_kind == "displacement" else _derive(u, fs, -1)
        v = u if input_kind == "velocity" else _derive(u, fs, 1)
        xs.append(x - x.mean())
        vs.append(v)
        fo.append(y)
    x, v, force = (np.concatenate(a) for a in (xs, vs, fo))
    a = np.column_stack([v, x, np.ones_like(x)])
    (c, k, b), *_ = np.linalg.lstsq(a, force, rcond=None)
    return LinearScales(
        0.0,
        float(c),
        float(k),
        float(np.sqrt(np.mean(x**2))),
        float(np.sqrt(np.mean(v**2))),
        float(np.sqrt(np.mean((force - force.mean()) ** 2))),
        "force",
        float(b),
    )


def _around(s: float, name: str, factor: float = FACTOR) -> tuple[float, float, str]:
    if not (np.isfinite(s) and s > 0):
        raise ValueError(
            f"the data box needs a positive scale for {name!r}; the record gives {s:.3g} "
            f"(set model.params.{name}.lower/upper)"
        )
    return (s / factor, s * factor, "log")


def _sym(s: float, name: str, factor: float = FACTOR) -> tuple[float, float, str]:
    s = abs(s)
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"the data box needs a scale for {name!r}; the record gives {s:.3g}")
    return (-factor * s, factor * s, "linear")


def data_box(
    model: str,
    sc: LinearScales,
    *,
    free: Mapping[str, bool] | None = None,
    fixed: Mapping[str, float] | None = None,
    exponent: tuple[float, float] = (2.0, 2.0),
) -> dict[str, tuple[float, float, str]]:
    """``{param: (lower, upper, scale)}`` from the scales ``sc`` for the parameters of ``model``
    the module docstring lists (step 2); an empty dict for a family without a data box.

    ``free`` and ``fixed`` (reference values) say which of ``boucwen_general``'s ``k`` and ``A``
    carries the stiffness. ``exponent`` is the range of Wen's exponent ``n`` the fit searches
    (its model box): the Bouc-Wen damper's ``gamma`` and ``beta`` scale as :math:`z_u^{-n}` with
    the yield displacement :math:`z_u` between ``x_rms / FACTOR`` and ``FACTOR x_rms``, so their
    box spans every corner of that displacement range and of ``exponent``.
    """
    free, fixed = dict(free or {}), dict(fixed or {})
    m, c, k, x = sc.m, sc.c, sc.k, sc.x_rms
    if model == "linear":
        return {"m": _around(m, "m"), "c": _around(c, "c"), "k": _around(k, "k")}
    if model in ("boucwen", "boucwen_general"):
        g = G_REF / (k * x**2) if k > 0 and x > 0 else float("nan")
        out = {"m": _around(m, "m"), "c": _around(c, "c"), "alpha": _around(g, "alpha")}
        lo, hi, _ = _around(g, "beta")
        out["beta"] = (-hi, -lo, "log")
        if model == "boucwen":
            return {**out, "A": _around(k, "A")}
        a_carries = free.get("A", True) or fixed.get("A", 1.0) != 0.0
        out["A"] = _around(k, "A")
        out["k"] = _sym(k, "k") if a_carries else _around(k, "k")
        out["k3"] = _sym(k / x**2 if x > 0 else float("nan"), "k3")
        return out
    if model == "valve_linear":
        if not m < 0:
            raise ValueError(f"the data box needs P3 = -1/m > 0; the record's fit gives m = {m:.3g}")
        return {"P1": _around(c / m, "P1"), "P2": _around(k / m, "P2"), "P3": _around(-1.0 / m, "P3")}
    f, v = sc.f_rms, sc.v_rms
    if model == "viscous_damper":
        # the fit F ~ c v + k x + b itself: its scales, and an offset box that holds b
        return {"c0": _sym(f / v, "c0"), "k0": _sym(f / x, "k0"), "f0": _sym(max(f, abs(sc.f0)), "f0")}
    if model == "boucwen_damper":
        if not (np.isfinite(x) and x > 0):
            raise ValueError(f"the data box needs a displacement scale; the record gives {x:.3g}")
        # (1 / (gamma + beta))^(1/n) is the yield displacement z_u: the box holds z_u^-n at every
        # corner of z_u in [x / FACTOR, FACTOR x] and n in ``exponent``
        corners = [z**-n for z in (x / FACTOR, x * FACTOR) for n in exponent]
        g_lo, g_hi = min(corners), max(corners)
        return {
            "c0": _sym(f / v, "c0"),
            "k0": _sym(f / x, "k0"),
            "x0": _sym(x, "x0"),
            "alpha": _around(f / x, "alpha"),
            # Wen's loop is bounded for |beta| <= gamma: beta takes either sign (a negative one
            # softens the loading branch, as MR dampers show), so it is searched linearly
            "beta": (-g_hi, g_hi, "linear"),
            "gamma": (g_lo, g_hi, "log"),
        }
    if model == "dahl":
        return {
            "Kx": (0.0, FACTOR * f / v, "linear"),
            "Kw": _around(f, "Kw"),
            # 1/rho is the pre-sliding travel: from the stroke's RMS down to a thousandth of it
            "rho": (1.0 / x, FACTOR**3 / x, "log"),
            "k0": _sym(f / x, "k0"),
            "F0": _sym(f, "F0"),
        }
    return {}


def dataset_scales(
    dataset: xr.Dataset, labels: Sequence[str] | None = None, hold: str = "zoh"
) -> LinearScales:
    """:func:`linear_scales` of the experiments ``labels`` (all by default) of ``dataset``, whose
    models hold the input as ``hold`` says."""
    recs = [(r.input, r.output) for r in data_records(dataset, labels)]
    attrs = dataset.attrs
    return linear_scales(recs, float(attrs["fs"]), attrs["input_kind"], attrs["output_kind"], hold)


def diagnosis_box(
    nominal: str,
    dataset: xr.Dataset,
    train: Sequence[str],
    bounds: Mapping[str, tuple[float, float]] | None = None,
    hold: str = "zoh",
) -> tuple[dict[str, tuple[float, float]], dict[str, str]]:
    """The diagnosis's nominal box: the data box of the training experiments ``train`` (searched
    linearly), the user's ``bounds`` winning parameter by parameter, the model file's box
    (:data:`pipeline.diagnose.core.NOMINAL_BOUNDS`) for any parameter without either.

    Returns
    -------
    ``({param: (lo, hi)}, {param: source})`` with each source one of :data:`SOURCES`.
    """
    from pipeline.diagnose.core import NOMINAL_BOUNDS

    bounds = dict(bounds or {})
    box = dict(NOMINAL_BOUNDS[nominal])
    source = dict.fromkeys(box, "model")
    if any(p not in bounds for p in box):
        try:
            derived = data_box(nominal, dataset_scales(dataset, list(train), hold))
        except ValueError as err:  # a record the linear fit cannot scale: the model file's box
            log.warning("%s; the diagnosis keeps the model file's box", err)
            derived = {}
        for p, (lo, hi, _) in derived.items():
            box[p], source[p] = (lo, hi), "data"
    for p, b in bounds.items():
        box[p], source[p] = tuple(map(float, b)), "user"
    return box, source


def summary(source: Mapping[str, str]) -> str:
    """One word for a box's sources (the fits table's ``box`` column): ``data``, ``user``,
    ``model``, or the sources with the user's parameters named (``data; user: k3``)."""
    kinds = sorted(set(source.values()), key=SOURCES.index)
    if len(kinds) == 1:
        return kinds[0]
    parts = [kinds[0]] + [f"{s}: {', '.join(p for p, v in source.items() if v == s)}" for s in kinds[1:]]
    return "; ".join(parts)


def resolve_model(model, dataset: xr.Dataset, *, mode: str = "auto", hold: str = "zoh"):
    """``model`` (a :class:`pipeline.settings.ModelConfig`) with the data box on every free
    parameter whose bounds the user did not set (``model.user_bounds``), and ``box_source`` saying
    where each parameter's box came from (:data:`SOURCES`).

    ``mode="model"`` keeps the model's box.
    """
    user = model.user_bounds or (False,) * len(model.param_names)
    source = ["user" if u else "model" for u in user]
    free = dict(zip(model.param_names, model.free, strict=True))
    lower, upper = list(model.lower), list(model.upper)
    scale = list(model.scale or ("linear",) * len(model.param_names))
    if mode != "model" and not all(u or not free[p] for p, u in zip(model.param_names, user, strict=True)):
        fixed = dict(zip(model.param_names, model.reference, strict=True))
        exponent = (2.0, 2.0)
        if "n" in free:
            i = model.param_names.index("n")
            exponent = (lower[i], upper[i]) if free["n"] else (fixed["n"], fixed["n"])
        derived = data_box(
            model.name, dataset_scales(dataset, hold=hold), free=free, fixed=fixed, exponent=exponent
        )
        for i, p in enumerate(model.param_names):
            if p in derived and not user[i] and free[p]:
                lower[i], upper[i], scale[i] = derived[p]
                source[i] = "data"
    return replace(
        model, lower=tuple(lower), upper=tuple(upper), scale=tuple(scale), box_source=tuple(source)
    )


def resolve(app, dataset: xr.Dataset | None):
    """``app`` (a :class:`pipeline.settings.AppConfig`) with its model's and its studies' models'
    boxes from the data where the user set none (:func:`resolve_model`); unchanged unless
    ``data.kind`` is ``file``.

    Raises
    ------
    ValueError
        when the record gives no usable scale for a parameter that needs one (naming it).
    """
    if dataset is None or app.data.kind != "file":
        return app
    app = replace(app, model=resolve_model(app.model, dataset, mode=app.data.box, hold=app.data.input_hold))
    if app.sweep is not None and app.sweep.studies:
        studies = tuple(
            replace(s, model=resolve_model(s.model, dataset, mode=app.data.box, hold=app.data.input_hold))
            if s.model
            else s
            for s in app.sweep.studies
        )
        app = replace(app, sweep=replace(app.sweep, studies=studies))
    return app
