"""A surrogate of the EDF valve of section 8, whose records are not public: a plant to generate data from.

The valve of the paper is a base-excited single-degree-of-freedom oscillator near 15.7 Hz whose
linear fits (Table 5) show more damping and a slightly lower natural frequency at the higher
seismic level. The surrogate reproduces that with a *physical* mechanism that is none of the
identification models: micro-slip in the valve's joints, modelled as an Iwan element (a parallel
bank of Jenkins elements: a spring in series with a Coulomb slider) beside a viscously damped
linear spring. The plant lives only here; nothing in :mod:`pipeline.models` or on the
identification path imports this module, and the identification code never reads the ``truth_*``
attributes it writes.

Command line: ``python -m pipeline.surrogate OUT.zarr [--seed S]`` writes the two-level data set
(``.zarr``, ``.nc`` or ``.csv``) for ``python -m pipeline ... data.path=OUT.zarr``.
"""

import argparse
import sys
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from types import MappingProxyType

import numpy as np
import xarray as xr
from numba import njit
from scipy import signal as sps

from pipeline import data
from pipeline.noise import scaled_noise

#: seismic levels: strong-phase RMS of the base acceleration, m/s^2 (a factor 5 apart)
DEFAULT_LEVELS: Mapping[str, float] = MappingProxyType({"low": 1.0, "high": 5.0})
#: pass band of the base acceleration, Hz (a shaking table's useful band around the valve's mode)
BAND_HZ = (2.0, 40.0)
#: order of the Butterworth band-pass (each edge rolls off at 4 x 20 dB per decade)
BAND_ORDER = 4
#: envelope break points as fractions of the duration: end of the rise, end of the strong phase
ENVELOPE_RISE = 0.15
ENVELOPE_STRONG_END = 0.5
#: e-folding time of the decay as a fraction of the duration (the record ends at about e^-4)
ENVELOPE_DECAY = 0.125


@dataclass(frozen=True)
class ValvePlant:
    """Parameters of the surrogate valve (per unit mass; SI units).

    Attributes
    ----------
    f_stick : natural frequency with every joint stuck, Hz. The low-level linear fit sees a
        little slip already and lands near Table 5's 9687 (rad/s)^2 (15.66 Hz).
    joint_fraction : share ``alpha = k_J / (k_0 + k_J)`` of the stuck stiffness carried by the
        joints; with every joint slipping the natural frequency falls by ``sqrt(1 - alpha)``.
    zeta : viscous damping ratio at ``f_stick`` (structural damping besides the joints).
    participation : participation factor ``mu`` of the base acceleration (paper's ``P3``).
    n_elements : Jenkins elements of the Iwan bank (a discrete approximation of a slip density).
    slip_min, slip_max : relative displacements (m) at which the first and the last element
        slip; the elements' slip displacements are spread uniformly between them.
    """

    f_stick: float = 15.75
    joint_fraction: float = 0.3
    zeta: float = 0.02
    participation: float = 1.2
    n_elements: int = 20
    slip_min: float = 0.2e-3
    slip_max: float = 4.0e-3

    def __post_init__(self) -> None:
        checks = {
            "f_stick": self.f_stick > 0,
            "joint_fraction": 0 <= self.joint_fraction < 1,
            "zeta": self.zeta >= 0,
            "participation": self.participation > 0,
            "n_elements": int(self.n_elements) == self.n_elements and self.n_elements >= 1,
            "slip_min": 0 < self.slip_min <= self.slip_max,
            "slip_max": np.isfinite(self.slip_max),
        }
        for key, ok in checks.items():
            if not ok:
                raise ValueError(f"ValvePlant.{key} = {getattr(self, key)!r} is out of range")

    def coefficients(self) -> tuple[float, float, np.ndarray, np.ndarray]:
        """``(k0, c0, k_el, f_el)``: linear stiffness, viscous coefficient, and each Jenkins
        element's stiffness and slip force (all per unit mass)."""
        w2 = (2 * np.pi * self.f_stick) ** 2
        k0 = (1 - self.joint_fraction) * w2
        c0 = 2 * self.zeta * np.sqrt(w2)
        n = int(self.n_elements)
        # midpoints of n equal bins of [slip_min, slip_max]: a uniform slip density (the classic
        # Iwan choice, whose dissipation grows as amplitude^3 at the onset of micro-slip)
        delta = self.slip_min + (np.arange(n) + 0.5) / n * (self.slip_max - self.slip_min)
        k_el = np.full(n, self.joint_fraction * w2 / n)
        return k0, c0, k_el, k_el * delta


@njit(cache=True)
def _joint_force(q, k_el, f_el, du):
    # Jenkins return map (play operator): each spring force moves with the displacement increment
    # du from the committed state and is clipped at its slip force. Exact while the displacement
    # is monotone over the increment, which holds on the fine step except at reversals.
    r = 0.0
    for j in range(q.shape[0]):
        t = q[j] + k_el[j] * du
        if t > f_el[j]:
            t = f_el[j]
        elif t < -f_el[j]:
            t = -f_el[j]
        r += t
    return r


@njit(cache=True)
def _simulate_plant(acc, h, k0, c0, mu, k_el, f_el, stride, out):
    """RK4 on (u, u') at the fine step ``h``, joints by return map, input linear between samples.

    ``acc`` is the base acceleration on the fine grid; ``out[m]`` receives the relative
    acceleration at fine sample ``m * stride`` (the recorded samples).
    """
    q = np.zeros(k_el.shape[0])
    u = 0.0
    v = 0.0
    m = 0
    n_fine = acc.shape[0]
    for i in range(n_fine):
        a0 = acc[i]
        g1 = -mu * a0 - c0 * v - k0 * u - _joint_force(q, k_el, f_el, 0.0)
        if i % stride == 0:
            out[m] = g1
            m += 1
        if i == n_fine - 1:
            break
        a1 = acc[i + 1]
        am = 0.5 * (a0 + a1)
        u2 = u + 0.5 * h * v
        v2 = v + 0.5 * h * g1
        g2 = -mu * am - c0 * v2 - k0 * u2 - _joint_force(q, k_el, f_el, u2 - u)
        u3 = u + 0.5 * h * v2
        v3 = v + 0.5 * h * g2
        g3 = -mu * am - c0 * v3 - k0 * u3 - _joint_force(q, k_el, f_el, u3 - u)
        u4 = u + h * v3
        v4 = v + h * g3
        g4 = -mu * a1 - c0 * v4 - k0 * u4 - _joint_force(q, k_el, f_el, u4 - u)
        un = u + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v = v + h / 6.0 * (g1 + 2.0 * g2 + 2.0 * g3 + g4)
        for j in range(q.shape[0]):
            t = q[j] + k_el[j] * (un - u)
            if t > f_el[j]:
                t = f_el[j]
            elif t < -f_el[j]:
                t = -f_el[j]
            q[j] = t
        u = un


def seismic_envelope(t: np.ndarray, duration: float) -> np.ndarray:
    """Rise, strong phase and decay of a seismic test (a Jennings-type envelope):

    .. math::

        e(t) = \\begin{cases} (t / t_1)^2 & t < t_1 \\\\ 1 & t_1 \\le t \\le t_2 \\\\
        \\exp(-(t - t_2) / \\tau) & t > t_2 \\end{cases}

    with :math:`t_1, t_2, \\tau` = :data:`ENVELOPE_RISE`, :data:`ENVELOPE_STRONG_END`,
    :data:`ENVELOPE_DECAY` times ``duration``.
    """
    t = np.asarray(t, dtype=float)
    t1, t2, tau = ENVELOPE_RISE * duration, ENVELOPE_STRONG_END * duration, ENVELOPE_DECAY * duration
    e = np.where(t < t1, (t / t1) ** 2, 1.0)
    return np.where(t > t2, np.exp(-(t - t2) / tau), e)


def base_acceleration(
    n_fine: int, fs_fine: float, duration: float, rms: float, rng: np.random.Generator
) -> np.ndarray:
    """Seismic-like base acceleration on the fine grid: Gaussian noise band-passed to
    :data:`BAND_HZ` (causal Butterworth), scaled to ``rms`` over the strong phase, times
    :func:`seismic_envelope`.

    Parameters
    ----------
    n_fine, fs_fine : samples and rate (Hz) of the fine grid.
    duration : record length (s) that scales the envelope.
    rms : RMS over the strong phase, m/s^2.
    rng : the generator that fixes the realisation.
    """
    t = np.arange(n_fine) / fs_fine
    sos = sps.butter(BAND_ORDER, BAND_HZ, btype="bandpass", fs=fs_fine, output="sos")
    w = sps.sosfilt(sos, rng.standard_normal(n_fine))
    strong = (t >= ENVELOPE_RISE * duration) & (t <= ENVELOPE_STRONG_END * duration)
    return w * (rms / np.sqrt(np.mean(w[strong] ** 2))) * seismic_envelope(t, duration)


def simulate_plant(
    acc_fine: np.ndarray, fs: float, oversample: int, plant: ValvePlant | None = None
) -> np.ndarray:
    """Noise-free relative acceleration of the plant at the recorded rate.

    Parameters
    ----------
    acc_fine : (n_fine,) base acceleration on the fine grid of rate ``fs * oversample``, with
        ``n_fine = (N - 1) * oversample + 1``; the record is ``acc_fine[::oversample]``.
    fs : recorded rate, Hz.
    oversample : fine steps per recorded sample.
    plant : the plant (default :class:`ValvePlant()`).

    Returns
    -------
    (N,) relative acceleration ``u''`` at ``t_i = i / fs``, from rest.
    """
    plant = ValvePlant() if plant is None else plant
    acc_fine = np.ascontiguousarray(acc_fine, dtype=float)
    if (acc_fine.size - 1) % oversample:
        raise ValueError(f"acc_fine has {acc_fine.size} samples; expected (N - 1) * {oversample} + 1")
    k0, c0, k_el, f_el = plant.coefficients()
    out = np.empty((acc_fine.size - 1) // oversample + 1)
    h = 1.0 / (fs * oversample)
    _simulate_plant(acc_fine, h, k0, c0, plant.participation, k_el, f_el, int(oversample), out)
    return out


def _level_seeds(seed: int, label: str) -> Sequence[np.random.SeedSequence]:
    # keyed by the label, not by position, so a level's record does not change when levels are
    # added or reordered: one child for the excitation, one for the measurement noise
    return np.random.SeedSequence(seed, spawn_key=(zlib.crc32(label.encode()),)).spawn(2)


def valve_surrogate(
    *,
    seed: int = 0,
    fs: float = 500.0,
    duration: float = 8.0,
    levels: Mapping[str, float] = DEFAULT_LEVELS,
    noise_nsr: float = 35.0,
    oversample: int = 16,
    plant: ValvePlant | None = None,
) -> xr.Dataset:
    """Two seismic levels of a surrogate EDF valve: base acceleration in, relative acceleration out.

    **The plant.** A valve on a shaking floor, relative displacement :math:`u` to the base,
    per unit mass:

    .. math::

        \\ddot u + c_0 \\dot u + k_0 u + \\sum_{j=1}^{n} q_j = -\\mu\\, \\ddot y(t), \\qquad
        \\dot q_j = \\begin{cases} k_j \\dot u & |q_j| < F_j \\ \\text{or}\\ q_j \\dot u < 0 \\\\
        0 & \\text{otherwise (slider } j \\text{ slips)} \\end{cases}

    where :math:`\\ddot y` is the absolute base acceleration and each :math:`q_j` the force of a
    Jenkins element (spring :math:`k_j` in series with a Coulomb slider of strength
    :math:`F_j = k_j \\delta_j`). The :math:`n` elements form an Iwan bank modelling micro-slip in
    the valve's bolted and clamped joints: equal stiffnesses :math:`k_j = \\alpha \\omega_s^2 / n`,
    slip displacements :math:`\\delta_j` spread uniformly over :math:`[\\delta_{min},
    \\delta_{max}]`, :math:`k_0 = (1 - \\alpha) \\omega_s^2`, :math:`c_0 = 2 \\zeta \\omega_s`,
    :math:`\\omega_s = 2 \\pi f_{stick}` (see :class:`ValvePlant` for the values: 15.75 Hz,
    :math:`\\alpha = 0.3`, :math:`\\zeta = 2\\%`, :math:`\\mu = 1.2`, :math:`n = 20`,
    :math:`\\delta \\in [0.2, 4]` mm). The recorded output is the relative acceleration plus white
    Gaussian measurement noise,

    .. math:: a_i = \\ddot u(t_i) + \\varepsilon_i, \\qquad
        \\sigma_\\varepsilon = \\frac{\\mathrm{NSR}}{100}\\, \\sigma(\\ddot u) \\quad \\text{(eq. 17)}.

    **The excitation.** For each level, Gaussian noise band-passed to 2-40 Hz (4th-order
    Butterworth), scaled to the level's RMS over the strong phase and shaped by a seismic
    envelope (:func:`seismic_envelope`: quadratic rise over the first 15 % of the record, strong
    phase to 50 %, exponential decay). The levels differ by amplitude and by realisation.

    **Why it reproduces Table 5's pattern.** With every slider stuck the valve is linear, with
    stiffness :math:`\\omega_s^2` and damping :math:`\\zeta` only. As the response grows the
    weakest sliders slip: the secant stiffness falls towards :math:`k_0` (softening, a lower
    :math:`P_2`) and each slipping element dissipates :math:`4 F_j (X - \\delta_j)` per cycle of
    amplitude :math:`X` (amplitude-dependent hysteretic damping, a larger :math:`P_1`). A linear
    fit (eq. 18) is the equivalent linearisation for its level's amplitude distribution, so the
    low- and high-level fits differ, and each predicts the other level poorly (cross MSE several
    times the own-level MSE), while the own-level MSE is dominated by the measurement noise
    (floor :math:`100 r^2 / (1 + r^2)` = 10.9 % at the default NSR of 35 %) and the
    unmodelled stick-slip. With the defaults, DE fits of eq. 18 (seeds 0-5 of the data) give
    P1 = 4.7-5.6, P2 = 9650-9770 (own MSE 11-12.5 %) at the low level and P1 = 8.3-10.8,
    P2 = 8790-9180 (own MSE 14-21 %) at the high level, P3 = 1.18-1.23 at both, and cross MSEs
    of 35-94 %, 2.7 to 5.4 times the own-level ones (Table 5: 5.42, 9687, 12.87 % and 11.87,
    9021, 16.10 %; cross 45.07 % and 41.87 %). The low level already slips a little, so a
    Bouc-Wen fit to it alone improves its own MSE only marginally and leaves the parameters that
    govern the high level poorly determined, as in section 8.3.1.

    **Numerics.** The plant is integrated from rest by classical RK4 on :math:`(u, \\dot u)` at
    the fine step :math:`1 / (f_s \\cdot \\text{oversample})`, the base acceleration generated on
    that fine grid and interpolated linearly within each step, the joint forces evaluated in every
    stage by the Jenkins return map from the committed state and committed at the end of the
    step. The record keeps every ``oversample``-th sample of the input and of the output, so the
    identification models (RK4 at :math:`1/f_s`, input held over each sample) do not share the
    data's discretisation.

    Parameters
    ----------
    seed : fixes every realisation (excitation and noise, each level from its own child
        ``SeedSequence`` keyed by the level's label).
    fs : recorded sampling rate, Hz; must exceed twice the band's upper edge.
    duration : record length per level, s; ``N = round(duration * fs)`` samples.
    levels : ``{label: strong-phase RMS of the base acceleration (m/s^2)}``, in experiment order.
    noise_nsr : output noise-to-signal ratio, percent (eq. 16), of each level's clean output.
    oversample : fine integration steps per recorded sample.
    plant : plant parameters (default :class:`ValvePlant()`).

    Returns
    -------
    xarray.Dataset
        The DESIGN dataset layout (:func:`pipeline.data.make_dataset`): ``input`` = base
        acceleration, ``output`` = measured relative acceleration, both m/s^2, attrs ``fs``,
        ``input_kind = "base_acceleration"``, ``output_kind = "acceleration"``, ``plant`` (a short
        description), ``source``, ``seed`` and the truth under ``truth_*`` (for blind checks only).
    """
    plant = ValvePlant() if plant is None else plant
    if not (np.isfinite(fs) and fs > 2 * BAND_HZ[1]):
        raise ValueError(f"fs = {fs!r} Hz must exceed twice the band's upper edge ({2 * BAND_HZ[1]} Hz)")
    n = round(duration * fs) if np.isfinite(duration) and duration > 0 else 0
    if n < 2:
        raise ValueError(f"duration = {duration!r} s gives {n} samples at fs = {fs} Hz; need at least 2")
    if int(oversample) != oversample or oversample < 1:
        raise ValueError(f"oversample must be a positive integer; got {oversample!r}")
    if not (np.isfinite(noise_nsr) and noise_nsr >= 0):
        raise ValueError(f"noise_nsr must be a finite percentage >= 0; got {noise_nsr!r}")
    if not levels:
        raise ValueError("levels is empty: give at least one {label: rms}")
    for label, rms in levels.items():
        if not (isinstance(label, str) and label):
            raise ValueError(f"level labels must be non-empty strings; got {label!r}")
        if not (np.isfinite(rms) and rms > 0):
            raise ValueError(f"level {label!r} has RMS {rms!r}; it must be positive and finite")
    oversample = int(oversample)
    n_fine = (n - 1) * oversample + 1
    inputs, outputs = {}, {}
    for label, rms in levels.items():
        excitation_seq, noise_seq = _level_seeds(seed, label)
        acc = base_acceleration(
            n_fine, fs * oversample, duration, float(rms), np.random.default_rng(excitation_seq)
        )
        clean = simulate_plant(acc, fs, oversample, plant)
        inputs[label] = acc[::oversample].copy()
        outputs[label] = clean + scaled_noise(clean, noise_nsr, np.random.default_rng(noise_seq))
    k0, c0, k_el, f_el = plant.coefficients()
    truth = {f"truth_{k}": v for k, v in asdict(plant).items()}
    truth.update(
        truth_k0=float(k0),
        truth_k_joints=float(k_el.sum()),
        truth_c0=float(c0),
        truth_slip_force_total=float(f_el.sum()),
        truth_noise_nsr=float(noise_nsr),
        truth_oversample=oversample,
        **{f"truth_level_{label}": float(rms) for label, rms in levels.items()},
    )
    attrs = {
        "plant": (
            "surrogate EDF valve: base-excited SDOF, viscous damping, linear spring in parallel with "
            f"an Iwan bank of {plant.n_elements} Jenkins (spring + Coulomb slider) elements "
            "(joint micro-slip); output relative acceleration plus white measurement noise"
        ),
        "source": "pipeline.surrogate.valve_surrogate",
        "seed": int(seed),
        "input_units": "m/s^2",
        "output_units": "m/s^2",
        **truth,
    }
    return data.make_dataset(inputs, outputs, fs, "base_acceleration", "acceleration", attrs=attrs)


def main(argv: Sequence[str] | None = None, prog: str = "python -m pipeline.surrogate") -> int:
    """``pipeline surrogate OUT [--seed S] [--fs HZ] [--duration S] [--noise-nsr PCT]`` (or ``python
    -m pipeline.surrogate``)."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Write the two-level surrogate valve data set (low, high) in the dataset layout.",
    )
    parser.add_argument("out", help="output file: .zarr, .nc or .csv")
    parser.add_argument("--seed", type=int, default=0, help="realisation seed (default 0)")
    parser.add_argument("--fs", type=float, default=500.0, help="sampling rate, Hz (default 500)")
    parser.add_argument("--duration", type=float, default=8.0, help="seconds per level (default 8)")
    parser.add_argument("--noise-nsr", type=float, default=35.0, help="output NSR, percent (default 35)")
    args = parser.parse_args(argv)
    try:
        data.check_extension(args.out)  # refuse a bad extension before simulating
    except ValueError as err:
        parser.error(str(err))
    ds = valve_surrogate(seed=args.seed, fs=args.fs, duration=args.duration, noise_nsr=args.noise_nsr)
    path = data.save(ds, args.out)
    labels = ", ".join(ds["experiment"].values)
    print(f"wrote {path} ({labels}; {ds.sizes['time']} samples at {ds.attrs['fs']} Hz)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
