"""Inputs at the RK4 stage times: the input hold, band-limited reconstruction, derived channels.

Every kernel of the package reads its inputs from two prepared arrays, computed once per record
(not per cost call):

- ``us (M,)``: the input at the ``M`` samples the model is simulated over (the readout uses it);
- ``st (K, 3)``: the input at the start, middle and end of each of the ``K = (M - 1) substeps``
  RK4 steps, step ``k = i substeps + j`` covering ``[t_i + j h, t_i + (j + 1) h]``, ``h = dt /
  substeps``. The start, middle and end are the times RK4's stages evaluate the input at.

Holds (``hold``), the signal between samples ``t_i`` and ``t_(i+1)``:

- ``"zoh"``: held at ``u_i`` (zero-order hold; how the paper's data were generated, and the
  right choice for a record of a zero-order-hold actuator command or a simulation that held it);
- ``"linear"``: the straight line from ``u_i`` to ``u_(i+1)`` (first-order hold; a continuous input
  sampled coarsely where nothing better is known);
- ``"bandlimited"``: the band-limited signal through the samples (Shannon reconstruction), for a
  record of a continuous input with no content above the Nyquist frequency, as anti-aliased
  measurements are (the Bouc-Wen benchmark's, the Silverbox's). A periodic record (one period of
  a periodic steady state) is reconstructed exactly by FFT (trigonometric interpolation); any
  other record by a Kaiser-windowed sinc of :data:`SINC_HALF_WIDTH` samples either side
  (:func:`sinc_kernel`), the record continued past its ends by odd reflection (which keeps value
  and slope continuous there) so that the ends carry no step. Samples are reproduced exactly.

Derived channels. A motion-driven model reads the displacement and the velocity; a record gives
one of them (the input kind) and :func:`channel_inputs` derives the other so that the model sees
one continuous motion, consistent with the hold of the given channel:

- velocity from a displacement: the derivative of the interpolated displacement. For ``"linear"``
  (and ``"zoh"``, whose held displacement has no usable derivative) that is the slope
  ``(x_(i+1) - x_i) / dt`` over each interval, so that ``int v dt`` over an interval is exactly
  its displacement step: a rate-independent model integrates exactly along the measured path,
  which needs no time base (a quasi-static test). At the samples (the readout) it is the mean of
  the two adjacent slopes (a central difference). For ``"bandlimited"`` it is the exact
  derivative of the reconstruction. Noise: differences amplify white displacement noise by about
  ``sqrt(2) / dt``; a noisy record should be low-passed before (anti-aliasing at recording, or
  in its loader).
- displacement from a velocity: the integral of the interpolated velocity from zero (exact: for
  ``"zoh"`` piecewise linear, for ``"linear"`` piecewise quadratic; for ``"bandlimited"`` by FFT
  for a periodic record, otherwise by Simpson's rule on a grid :data:`INTEGRAL_OVERSAMPLING`
  times finer than the stage grid). Drift: a velocity offset integrates to a ramp, so the least
  squares line through the integrated samples is removed (from every stage value too); for a
  periodic record the mean velocity is removed before integrating and the mean displacement
  after. The displacement's origin is therefore arbitrary: models give it an offset parameter.

Periodic records. A record marked periodic (one period of a periodic steady state) is simulated
over ``periods`` repetitions: the arrays cover ``M = periods N`` samples, the signal continuing from
the last sample of a period into the first of the next.
"""

import numpy as np

#: the input holds every model takes
HOLDS = ("zoh", "linear", "bandlimited")
#: samples either side of the windowed-sinc kernel of the band-limited hold (non-periodic records)
SINC_HALF_WIDTH = 64
#: Kaiser window shape of that kernel. Measured on sums of sines up to 0.9 of the Nyquist frequency,
#: away from the ends: errors near 1e-9 of the amplitude (derivative 4e-9); with (32, 8) they were 2e-4
SINC_BETA = 20.0
#: how much finer than the stage grid a band-limited velocity is integrated (Simpson's rule)
INTEGRAL_OVERSAMPLING = 8
#: channels a kernel can read that one record kind gives the other of
DERIVABLE = {("displacement", "velocity"): "derivative", ("velocity", "displacement"): "integral"}


def check_hold(hold: object) -> str:
    """``hold`` if it is one of :data:`HOLDS`, else a ``ValueError`` naming it."""
    if hold not in HOLDS:
        raise ValueError(f"input hold {hold!r} is not one of {', '.join(HOLDS)}")
    return str(hold)


# --------------------------------------------------------------------------------------------------
# band-limited reconstruction on a fine grid


def sinc_kernel(factor: int, derivative: bool = False) -> np.ndarray:
    """Taps of the Kaiser-windowed sinc at ``1 / factor`` sample spacing, ``2 K factor + 1`` of
    them (``K`` = :data:`SINC_HALF_WIDTH`), centred; in units of one sample interval.

    ``k(tau) = sinc(tau) w(tau)``, ``w(tau) = I0(beta sqrt(1 - (tau/K)^2)) / I0(beta)``; with
    ``derivative`` its derivative ``dk/dtau``. The taps at the whole samples other than the centre
    are set to exactly zero (they are ``sinc``'s zeros), so the reconstruction goes through the
    samples exactly; each phase of the value kernel is normalised to unit sum (a constant is
    reconstructed exactly), each phase of the derivative kernel to zero sum.
    """
    from scipy.special import i0, i1

    K, beta = SINC_HALF_WIDTH, SINC_BETA
    tau = np.arange(-K * factor, K * factor + 1) / factor
    r = np.sqrt(np.clip(1.0 - (tau / K) ** 2, 0.0, None))
    w = i0(beta * r) / i0(beta)
    s = np.sinc(tau)
    whole = np.isclose(tau, np.round(tau)) & (np.round(tau) != 0)
    if not derivative:
        k = s * w
        k[whole] = 0.0
        k[tau == 0] = 1.0
        for p in range(1, factor):  # every phase but the samples' own sums to one
            k[p::factor] /= k[p::factor].sum()
        return k
    with np.errstate(divide="ignore", invalid="ignore"):
        ds = np.where(tau != 0, (np.cos(np.pi * tau) - s) / tau, 0.0)
        i1_over_r = np.where(r > 1e-12, i1(beta * r) / r, beta / 2.0)
    dw = -beta * tau / (K**2 * i0(beta)) * i1_over_r
    k = ds * w + s * dw
    k[whole] = ds[whole] * w[whole]  # sinc's own zero there: only its slope term remains
    for p in range(factor):
        k[p::factor] -= k[p::factor].mean()
    return k


def bandlimited_grid(x: np.ndarray, factor: int, *, periodic: bool, derivative: bool = False) -> np.ndarray:
    """The band-limited signal through the samples ``x`` (or its derivative, per sample
    interval) at ``1 / factor`` sample spacing.

    Returns ``(N - 1) factor + 1`` values from the first sample to the last for a record, and
    ``N factor`` values over one period (the next period's first sample excluded) for a periodic
    one.
    """
    n = x.size
    if periodic:
        spec = np.fft.rfft(x)
        fine = np.zeros(n * factor // 2 + 1, dtype=complex)
        fine[: spec.size] = spec
        if n % 2 == 0:  # the Nyquist line: half of it is the other side's, for a real cosine
            fine[n // 2] *= 0.5
        if derivative:
            fine *= 2j * np.pi * np.arange(fine.size) / n
            if n % 2 == 0:
                fine[n // 2] = 0.0  # a cosine at Nyquist has no defined slope between samples
        return np.fft.irfft(fine, n * factor) * factor
    from scipy.signal import upfirdn

    K = SINC_HALF_WIDTH
    # odd reflection about each end: value and slope stay continuous, so the ends ring little
    ext = np.pad(x, K, mode="reflect", reflect_type="odd")
    y = upfirdn(sinc_kernel(factor, derivative), ext, up=factor)
    start = 2 * K * factor
    return y[start : start + (n - 1) * factor + 1]


# --------------------------------------------------------------------------------------------------
# one channel at the samples and the stage times


def _stages_from_grid(grid: np.ndarray, substeps: int, n_steps: int) -> np.ndarray:
    """``st (K, 3)`` from values on the half-step grid (``2 substeps`` points per sample)."""
    st = np.empty((n_steps, 3))
    st[:, 0] = grid[0 : 2 * n_steps : 2]
    st[:, 1] = grid[1 : 2 * n_steps + 1 : 2]
    st[:, 2] = grid[2 : 2 * n_steps + 2 : 2]
    return st


def _tile(a: np.ndarray, periods: int, length: int) -> np.ndarray:
    return np.tile(a, periods)[:length] if periods > 1 or a.size != length else a


def _held_values(x: np.ndarray, substeps: int, hold: str, periodic: bool, periods: int, m: int):
    """``(us, st)`` of a given channel."""
    n_steps = (m - 1) * substeps
    us = _tile(x, periods, m) if periodic else x
    if hold == "zoh":
        st = np.repeat(np.repeat(us[:-1], substeps)[:, None], 3, axis=1)
        return us, st
    if hold == "linear":
        nxt = us[1:]  # tiled, a periodic record continues from its last sample into its first
        # the same arithmetic as a kernel interpolating itself: f0 = u_i + j slope, fm, f1 from f0
        slope = (nxt - us[:-1]) / substeps
        j = np.tile(np.arange(substeps, dtype=float), m - 1)
        s = np.repeat(slope, substeps)
        f0 = np.repeat(us[:-1], substeps) + j * s
        return us, np.column_stack([f0, f0 + 0.5 * s, f0 + s])
    factor = 2 * substeps
    grid = bandlimited_grid(x, factor, periodic=periodic)
    if periodic:
        grid = np.tile(grid, periods + 1)[: (m - 1) * factor + 1]
    return us, _stages_from_grid(grid, substeps, n_steps)


def _slopes(x: np.ndarray, dt: float, periodic: bool, periods: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-interval slopes of the piecewise-linear signal and the central differences at the
    samples (one-sided at the ends of a non-periodic record)."""
    if periodic:
        d = (np.roll(x, -1) - x) / dt  # interval i of a period: x_i to x_(i+1), wrapping
        slopes = np.tile(d, periods)[: m - 1]
        us = _tile(0.5 * (d + np.roll(d, 1)), periods, m)
        return slopes, us
    slopes = np.diff(x) / dt
    us = np.empty(m)
    us[0], us[-1] = slopes[0], slopes[-1]
    us[1:-1] = 0.5 * (slopes[:-1] + slopes[1:])
    return slopes, us


def _derivative_values(x, dt, substeps, hold, periodic, periods, m):
    n_steps = (m - 1) * substeps
    if hold in ("zoh", "linear"):
        slopes, us = _slopes(x, dt, periodic, periods, m)
        st = np.repeat(np.repeat(slopes, substeps)[:, None], 3, axis=1)
        return us, st
    factor = 2 * substeps
    grid = bandlimited_grid(x, factor, periodic=periodic, derivative=True) / dt
    if periodic:
        grid = np.tile(grid, periods + 1)[: (m - 1) * factor + 1]
    return grid[::factor][:m].copy(), _stages_from_grid(grid, substeps, n_steps)


def _integral_values(v, dt, substeps, hold, periodic, periods, m):
    n_steps = (m - 1) * substeps
    h = dt / substeps
    if periodic:
        v = v - v.mean()  # a periodic motion has no mean velocity; the rest would drift
    if hold in ("zoh", "linear"):
        vs = _tile(v, periods, m) if periodic else v
        cur, nxt = vs[:-1], vs[1:]
        if hold == "zoh":
            steps = cur * dt
        else:
            steps = 0.5 * (cur + nxt) * dt
        us = np.concatenate([[0.0], np.cumsum(steps)])
        tau = np.tile(np.arange(substeps, dtype=float), m - 1)[:, None] * h + np.array([0.0, 0.5, 1.0]) * h
        x0 = np.repeat(us[:-1], substeps)[:, None]
        a = np.repeat(cur, substeps)[:, None]
        st = x0 + a * tau
        if hold == "linear":
            b = np.repeat((nxt - cur) / dt, substeps)[:, None]
            st = st + 0.5 * b * tau**2
    else:
        factor = 2 * substeps
        if periodic:
            n = v.size
            spec = np.fft.rfft(v)
            fine = np.zeros(n * factor // 2 + 1, dtype=complex)
            fine[: spec.size] = spec
            k = np.arange(1, spec.size)
            fine[1 : spec.size] /= 2j * np.pi * k / (n * dt)
            fine[0] = 0.0
            if n % 2 == 0:
                fine[n // 2] = 0.0
            grid = np.fft.irfft(fine, n * factor) * factor
            grid = np.tile(grid, periods + 1)[: (m - 1) * factor + 1]
        else:
            from scipy.integrate import cumulative_simpson

            r = INTEGRAL_OVERSAMPLING
            fine = bandlimited_grid(v, factor * r, periodic=False)
            xs = cumulative_simpson(fine, dx=dt / (factor * r), initial=0.0)
            grid = xs[::r]
        us = grid[::factor][:m].copy()
        st = _stages_from_grid(grid, substeps, n_steps)
    if periodic:
        shift = us[-v.size :].mean()
        return us - shift, st - shift
    # drift: the least-squares line through the samples, removed everywhere
    t = np.arange(m) * dt
    slope, intercept = np.polyfit(t, us, 1)
    t_stage = (np.repeat(np.arange(m - 1) * dt, substeps) + np.tile(np.arange(substeps) * h, m - 1))[:, None]
    t_stage = t_stage + np.array([0.0, 0.5, 1.0]) * h
    return us - (intercept + slope * t), st - (intercept + slope * t_stage)


def channel_inputs(
    x: np.ndarray,
    dt: float,
    substeps: int,
    hold: str,
    *,
    operation: str = "value",
    periodic: bool = False,
    periods: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """One input channel at the samples and at the RK4 stage times (module docstring).

    Parameters
    ----------
    x : (N,) the recorded channel (one period when ``periodic``).
    dt : sample interval.
    substeps : RK4 steps per sample.
    hold : one of :data:`HOLDS`.
    operation : ``"value"`` (the channel itself), ``"derivative"`` (a velocity from a
        displacement) or ``"integral"`` (a displacement from a velocity, detrended).
    periodic, periods : simulate ``periods`` repetitions of a periodic record.

    Returns
    -------
    ``us (M,)`` and ``st (K, 3)``, ``M = periods N`` if periodic else ``N``, ``K = (M - 1) substeps``.
    """
    x = np.ascontiguousarray(x, dtype=float)
    m = x.size * periods if periodic else x.size
    if operation == "value":
        return _held_values(x, substeps, hold, periodic, periods, m)
    if operation == "derivative":
        return _derivative_values(x, dt, substeps, hold, periodic, periods, m)
    if operation == "integral":
        return _integral_values(x, dt, substeps, hold, periodic, periods, m)
    raise ValueError(f"unknown channel operation {operation!r}")
