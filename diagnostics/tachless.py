"""Speed and shaft angle without a tach: the phase of a gear mesh harmonic, demodulated.

Tachless order tracking (Bonnardot, El Badaoui, Randall, Danière and Guillet 2005, "Use of the
acceleration signal of a gearbox in order to perform angular resampling (with limited speed
fluctuation)", Mech. Syst. Signal Process. 19(4); Combet and Gelman 2007): the mesh of a pinion of
``teeth`` teeth turning at f Hz puts a harmonic at ``harmonic x teeth x f``. Its phase, unwrapped and
divided by ``harmonic x teeth``, is the shaft angle (plus a constant), and a revolution starts each
time that angle passes a whole number: a derived tach, one pulse per revolution, from the vibration
alone.

The harmonic is isolated by complex demodulation, the streaming form of "band-pass, then the
analytic signal (Hilbert)": the samples are multiplied by ``exp(-2 pi j psi)`` where ``psi`` is the
phase of a numerically controlled oscillator at the harmonic's current frequency, low-pass filtered
to ``bandwidth`` Hz by two linear-phase FIR stages (the first decimates by ``decimation``), and the
phase of the result is added back to ``psi``. The oscillator follows the speed: after each frame of
``frame`` samples its frequency is set to the harmonic's frequency measured over that frame,
extrapolated by its rate of change to the next frame. Because the low-pass is linear-phase, the phase
is exact for any residual frequency inside the passband, whatever the oscillator did.

``bandwidth`` (default half the nominal shaft speed) bounds what the angle follows: speed changes
slower than about ``bandwidth`` Hz are tracked, faster ones (and the shaft-order sidebands around the
harmonic, which a crack or an eccentricity puts there, at +-1 shaft order and beyond) are rejected by
60 dB, so the derived angle does not absorb the modulation the synchronous features look for.

Start, and after a gap or a lost lock: the first ``acquire`` samples are searched for the harmonic's
spectral peak within ``speed_range`` of the nominal speed (the range must not reach a neighbouring
harmonic: ``speed_range < 1 / (2 harmonic + 1)``); a peak less than ``min_snr`` times the median of
that band is no lock, and the next ``acquire`` samples are tried. While the harmonic is lost, samples
pass on without pulses (synchronous features are then not computable, as without a tach).

Streaming and exact: :meth:`TachlessTracker.push` takes chunks of any size and returns the same
samples, delayed, with the derived pulses among them (:class:`DerivedTachSegment`); every decision is
taken on frames fixed by the absolute sample index, so any chunking gives, to the bit, the same output.
The delay is bounded: one frame plus the filters' group delay (:attr:`TachlessTracker.latency`, about
0.2 s at the paper's rig), plus ``acquire`` samples at a (re)start. The derived angle's zero is
arbitrary: the first revolution starts where the tracker locked, and since the mesh phase fixes the
shaft angle only modulo one tooth, it is the same tooth only within an unbroken lock.

>>> import numpy as np
>>> fs, teeth, shaft = 30_800.0, 14, 22.0
>>> n = np.arange(3 * 30_800)
>>> x = np.cos(2 * np.pi * teeth * 22.3 * n / fs) + 0.1 * np.random.default_rng(0).normal(size=n.size)
>>> tracker = TachlessTracker(fs, teeth, shaft)
>>> pulses = np.concatenate([s.pulses for s in tracker.push(0, x)])
>>> round(float(fs / np.median(np.diff(pulses))), 2)  # the speed the pulses give, Hz
22.3
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from diagnostics.errors import ParameterError, StateError
from diagnostics.mesh_harmonic import find_mesh_harmonic, safe_speed_range

_NO_PULSES = np.zeros(0, dtype=np.int64)
_NO_PULSES.flags.writeable = False
ATTENUATION_DB = 60.0  # stopband of both low-pass stages
MAX_AUTO_HARMONIC = 5  # harmonic None chooses among the first this many


STATE_VERSION = 1


@dataclass(frozen=True, eq=False)
class DerivedTachSegment:
    """Samples the tracker has finished with: ``samples[i]`` is sample ``first_index + i``; ``pulses``
    the absolute indices of the derived revolution starts among them; ``angle[i]`` the derived shaft
    angle at sample ``first_index + i`` in revolutions from the lock's start (None when not
    ``locked``: passed on without an angle or pulses)."""

    first_index: int
    samples: np.ndarray
    pulses: np.ndarray
    angle: np.ndarray | None = None

    @property
    def locked(self) -> bool:
        return self.angle is not None


def _stage(history: np.ndarray, x: np.ndarray, reversed_taps: np.ndarray, take: np.ndarray):
    """One FIR stage on a stream: its outputs where ``take`` (rows of buffer positions, one row per
    output) says, the buffer being the history then ``x``; and the new history."""
    buf = np.concatenate([history, x])
    return buf[take] @ reversed_taps, buf[len(buf) - len(history) :]


def _lowpass(numtaps_for: float, cutoff: float, fs: float, width: float) -> np.ndarray:
    """Odd-length Kaiser-window FIR low-pass (integer group delay), unit gain at DC."""
    from scipy import signal  # here: importing scipy.signal costs a node's start-up ~0.3 s otherwise

    numtaps, beta = signal.kaiserord(ATTENUATION_DB, width / (0.5 * fs))
    numtaps = max(int(numtaps), int(numtaps_for)) | 1
    taps = signal.firwin(numtaps, cutoff, window=("kaiser", beta), fs=fs)
    return taps / taps.sum()


class TachlessTracker:
    """Derived tach pulses (one per shaft revolution) from the phase of a mesh harmonic; see the
    module docstring.

    ``sample_rate`` (Hz), ``teeth`` (pinion), ``shaft_hz`` (nominal speed, where the search starts),
    ``harmonic`` (which mesh harmonic to follow), ``bandwidth`` (Hz of the phase demodulation,
    default ``0.5 * shaft_hz``), ``speed_range`` (fraction of the nominal speed the start-up search
    covers; default 0.25, narrower above the first harmonic: ``0.8 / (2 harmonic + 1)``), ``min_snr`` (peak over the band's median power for a lock), ``acquire`` (samples of the
    search, default 8 nominal revolutions), ``frame`` (samples between oscillator updates, default
    half a nominal revolution; rounded up to whole decimation steps), ``max_acceleration`` (Hz/s of
    shaft speed the oscillator may follow, default ``shaft_hz`` per second).
    """

    def __init__(
        self,
        sample_rate: float,
        teeth: int,
        shaft_hz: float,
        harmonic: int | None = None,
        bandwidth: float | None = None,
        speed_range: float | None = None,
        min_snr: float = 100.0,
        acquire: int | None = None,
        frame: int | None = None,
        max_acceleration: float | None = None,
    ):
        for name, value in (("sample_rate", sample_rate), ("shaft_hz", shaft_hz)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")
        if isinstance(teeth, bool) or not isinstance(teeth, (int, np.integer)) or teeth < 1:
            raise ParameterError(f"teeth must be an integer >= 1, got {teeth!r}")
        if harmonic is not None and (isinstance(harmonic, bool) or not isinstance(harmonic, (int, np.integer)) or harmonic < 1):
            raise ParameterError(f"harmonic must be an integer >= 1 or None (the strongest), got {harmonic!r}")
        first = 1 if harmonic is None else int(harmonic)
        if speed_range is None:  # as wide as is safe: 0.25 for the first harmonic, 0.16 for the second...
            speed_range = safe_speed_range(first)
        if not 0 < speed_range < 1 / (2 * first + 1):
            raise ParameterError(
                f"speed_range must be in (0, {1 / (2 * first + 1):.3g}) for harmonic {first}, so that the search "
                f"cannot reach the neighbouring harmonics; got {speed_range!r}"
            )
        if not min_snr > 1:
            raise ParameterError(f"min_snr must be > 1, got {min_snr!r}")
        self.sample_rate = float(sample_rate)
        self.teeth = int(teeth)
        self.shaft_hz = float(shaft_hz)
        self.bandwidth = float(bandwidth) if bandwidth is not None else 0.5 * self.shaft_hz
        if not 0 < self.bandwidth < self.shaft_hz:
            raise ParameterError(
                f"bandwidth must be in (0, shaft_hz = {self.shaft_hz:g}) Hz, so that the first shaft-order sidebands "
                f"are rejected; got {bandwidth!r}"
            )
        self.speed_range = float(speed_range)
        self.min_snr = float(min_snr)
        self.max_acceleration = float(max_acceleration) if max_acceleration is not None else self.shaft_hz
        if not self.max_acceleration > 0:
            raise ParameterError(f"max_acceleration must be > 0 Hz/s, got {max_acceleration!r}")

        def fits(h: int, r: float) -> bool:
            return h * self.teeth * self.shaft_hz * (1 + r) + 1.5 * self.bandwidth < 0.5 * self.sample_rate

        if not fits(first, self.speed_range):
            raise ParameterError(
                f"harmonic {first} of the mesh ({first * self.teeth * self.shaft_hz:g} Hz with the speed range "
                f"+-{self.speed_range:g}) is above the Nyquist frequency {0.5 * self.sample_rate:g} Hz"
            )
        # None: each lock follows the strongest of the first harmonics (the angle's error falls as
        # the harmonic's order times the square root of its signal-to-noise ratio).
        self.harmonic = None if harmonic is None else first
        self.harmonics = [first] if harmonic is not None else [
            h for h in range(1, MAX_AUTO_HARMONIC + 1) if fits(h, safe_speed_range(h))]
        self.order = first * self.teeth  # shaft orders of the harmonic followed (set at each lock)
        fs = self.sample_rate
        b = self.bandwidth
        # Stage A at the full rate: passes |f| < 1.5 b, rejects what would alias onto it after the
        # decimation to about 16 b; stage B at the decimated rate: the band itself, flat to 0.5 b,
        # 60 dB down from 1.5 b (0.75 shaft orders with the default bandwidth).
        self.decimation = max(1, int(fs // (16.0 * b)))
        low_rate = fs / self.decimation
        self._taps_a = _lowpass(1, 0.5 * low_rate, fs, low_rate - 3.0 * b) if self.decimation > 1 else np.ones(1)
        self._taps_b = _lowpass(3, b, low_rate, b)
        self._rev_a = self._taps_a[::-1].copy()
        self._rev_b = self._taps_b[::-1].copy()
        self._delay_a = (len(self._taps_a) - 1) // 2
        self._delay_b = (len(self._taps_b) - 1) // 2
        nominal_rev = fs / self.shaft_hz
        d = self.decimation
        frame = int(frame) if frame is not None else int(0.5 * nominal_rev)
        self.frame = max(d, -(-frame // d) * d)
        acquire = int(acquire) if acquire is not None else int(8 * nominal_rev)
        self.acquire = max(acquire, 64, self.frame)
        # Phase points the oscillator's frequency is fitted to: the last 2 nominal revolutions.
        self._fit_points = max(8, int(2 * nominal_rev / d))
        # Buffer positions of each output of a frame: stage A ends at every d-th sample, stage B at
        # every stage-A output (a frame is a whole number of decimation steps).
        na, nb = len(self._taps_a), len(self._taps_b)
        self._take_a = (d - 1 + d * np.arange(self.frame // d))[:, None] + np.arange(na)[None, :]
        self._take_b = np.arange(self.frame // d)[:, None] + np.arange(nb)[None, :]
        # The parabola through the fit's points, equally spaced d samples apart, ending at u = 0:
        # its coefficients are a fixed projection of the phases (least squares, computed once).
        u = (np.arange(self._fit_points) - (self._fit_points - 1)) * d / fs
        self._fit_projection = np.linalg.pinv(np.vander(u, 3))
        self.counters = {"locks": 0, "losses": 0, "failed_searches": 0, "pulses": 0}
        self.harmonic_followed: int | None = None  # the harmonic of the current (or last) lock
        self._reset(None)

    # -- public ---------------------------------------------------------------------------------

    @property
    def latency(self) -> int:
        """Samples from a sample's arrival to its output while locked (at most): a frame plus the
        group delay of both filters."""
        return self.frame + self._delay_a + self.decimation * self._delay_b + self.decimation

    @property
    def locked(self) -> bool:
        return self._mode == "locked"

    @property
    def next_index(self) -> int | None:
        """The sample index the stream is expected to continue with (None before the first push)."""
        return self._next

    @property
    def held(self) -> int:
        """Samples pushed and not yet passed on in a segment (the tracker's delay)."""
        return 0 if self._next is None else self._next - self._emit_next

    @property
    def speed_hz(self) -> float | None:
        """The shaft speed last measured (Hz), None before a lock."""
        return None if self._f_est is None else self._f_est / self.order

    def describe(self) -> str:
        """One line on what the tracker found (for a summary or a status)."""
        c = self.counters
        if not c["locks"]:
            snr = "" if self.last_snr is None else f" (best search SNR {self.last_snr:.0f} < {self.min_snr:g})"
            return (f"derived tach: no mesh harmonic found near {self.teeth} teeth x {self.shaft_hz:g} Hz +-"
                    f"{self.speed_range:.0%}{snr}; the synchronous features had no revolutions")
        speed = "" if self.speed_hz is None else f", last speed {self.speed_hz:.4g} Hz"
        return (f"derived tach: harmonic {self.harmonic_followed} of the mesh followed, {c['pulses']} revolutions, "
                f"{c['locks']} lock(s), {c['losses']} lost, {c['failed_searches']} failed search(es){speed}")

    def push(self, first_index: int, samples: np.ndarray) -> list[DerivedTachSegment]:
        """Feed a chunk (sample ``first_index`` first); the segments now finished, in order. A chunk
        that does not continue the stream ends the lock: what was held is passed on, the search
        starts again at ``first_index``."""
        x = np.asarray(samples, dtype=np.float64)
        if x.ndim != 1:
            raise ParameterError(f"samples must be one-dimensional, got shape {x.shape}")
        first_index = int(first_index)
        out: list[DerivedTachSegment] = []
        if self._next is not None and first_index != self._next:
            out += self.flush()
            self._reset(first_index)
        if self._next is None:
            self._reset(first_index)
        if x.size == 0:
            return out
        self._buffer = np.concatenate([self._buffer, x]) if self._buffer.size else x.copy()
        self._next = first_index + x.size
        while True:
            ready = self._next - self._processed
            if self._mode == "searching":
                if ready < self.acquire:
                    break
                self._search()
            else:
                if ready < self.frame:
                    break
                self._track_frame()
            out += self._emit()  # at each step: a lock lost and found again within one chunk
        return out

    def flush(self) -> list[DerivedTachSegment]:
        """Pass on everything held (the end of the stream, or before a gap): the samples whose angle
        is known with their pulses, the rest without. The lock ends."""
        out = self._emit()
        if self._next is not None and self._emit_next < self._next:
            out.append(self._segment(self._next))
        self._reset(self._next)
        return out

    # -- the search -----------------------------------------------------------------------------

    def _search(self) -> None:
        """Look for the harmonic in the next ``acquire`` samples; lock onto it or give them up."""
        start = self._processed
        x = self._buffer[start - self._buffer_start : start - self._buffer_start + self.acquire]
        found = find_mesh_harmonic(x, self.sample_rate, self.teeth * self.shaft_hz, self.harmonics,
                                   self.speed_range, self.min_snr, choose=self.harmonic is None)
        self.last_snr = found.snr
        if found.harmonic is None:
            self.counters["failed_searches"] += 1
            self._processed += x.size
            self._free_until = self._processed
            return
        harmonic, f = found.harmonic, found.frequency
        self.order = harmonic * self.teeth
        self.harmonic_followed = harmonic
        self.counters["locks"] += 1
        self._mode = "locked"
        self._grid = start
        self._fc = f
        self._f_est = f
        self._psi = 0.0
        self._f_lock = f
        self._hist_a = np.zeros(len(self._taps_a) - 1, dtype=np.complex128)
        self._hist_b = np.zeros(len(self._taps_b) - 1, dtype=np.complex128)
        self._hist_pa = np.zeros(len(self._taps_a) - 1)
        self._hist_pb = np.zeros(len(self._taps_b) - 1)
        self._outputs_a = 0
        self._points_c: list[int] = []
        self._points_phi: list[float] = []
        self._residual = None
        self._residual_a = None
        self._zero = None
        self._amplitude = None
        self._fit_c: list[int] = []
        self._fit_phi: list[float] = []

    # -- tracking -------------------------------------------------------------------------------

    def _track_frame(self) -> None:
        fs, d, m = self.sample_rate, self.decimation, self.frame
        start = self._processed
        x = self._buffer[start - self._buffer_start : start - self._buffer_start + m]
        steps = np.arange(m, dtype=np.float64)
        psi = self._psi + steps * (self._fc / fs)  # the oscillator's phase, cycles
        # Its departure from the lock's fixed frequency, filtered like the signal: the phase added
        # back is the oscillator's phase as the filters saw it, so that changing the oscillator's
        # frequency does not change the measured phase (the filters pass a straight line exactly).
        dev = psi - (start - self._grid + steps) * (self._f_lock / fs)
        mixed = x * np.exp(-2j * np.pi * np.mod(psi, 1.0))
        y_a, self._hist_a = _stage(self._hist_a, mixed, self._rev_a, self._take_a)
        p_a, self._hist_pa = _stage(self._hist_pa, dev, self._rev_a, self._take_a)
        y_b, self._hist_b = _stage(self._hist_b, y_a, self._rev_b, self._take_b)
        p_b, self._hist_pb = _stage(self._hist_pb, p_a, self._rev_b, self._take_b)
        ends = start + d - 1 + d * np.arange(len(y_a))  # the sample each stage-A output ends at
        counts = self._outputs_a + 1 + np.arange(len(y_a))  # stage-A outputs so far, this one included
        self._outputs_a += len(y_a)
        # Valid once both filters hold only samples from the lock on.
        valid = (ends - self._grid + 1 >= len(self._taps_a)) & (counts >= len(self._taps_b) + (len(self._taps_a) - 1) // d + 1)
        centres = ends - self._delay_a - d * self._delay_b
        self._psi = float(self._psi + m * self._fc / fs)
        self._processed += m
        # The oscillator is steered from stage A (wide, 0.4 revolutions of delay less): its phase
        # over the last revolutions, where a shaft-order modulation averages out.
        full_a = ends - self._grid + 1 >= len(self._taps_a)
        if np.any(full_a):
            centres_a = ends[full_a] - self._delay_a
            r_a = self._unwrap(np.angle(y_a[full_a]) / (2 * np.pi), "_residual_a")
            self._steer(centres_a, (centres_a - self._grid) * (self._f_lock / fs) + p_a[full_a] + r_a)
            if self._mode != "locked":
                return
        if np.any(valid):
            base = (centres[valid] - self._grid) * (self._f_lock / fs) + p_b[valid]
            self._phase_points(centres[valid], y_b[valid], base)

    def _unwrap(self, r: np.ndarray, attribute: str) -> np.ndarray:
        """Residual phases (cycles) continued from the last one kept in ``attribute``."""
        last = getattr(self, attribute)
        previous = r[0] if last is None else last
        step = np.diff(np.concatenate([[previous], r]))
        r = previous + np.cumsum(step - np.round(step))
        setattr(self, attribute, float(r[-1]))
        return r

    def _steer(self, centres: np.ndarray, phi: np.ndarray) -> None:
        """Set the oscillator's frequency for the next frame: a parabola fitted to the harmonic's
        phase over the last two nominal revolutions, extrapolated to the next frame's middle."""
        fs = self.sample_rate
        self._fit_c = (self._fit_c + centres.tolist())[-self._fit_points :]
        self._fit_phi = (self._fit_phi + phi.tolist())[-self._fit_points :]
        if len(self._fit_c) < 3:
            return
        c = np.asarray(self._fit_c, dtype=np.float64)
        phases = np.asarray(self._fit_phi) - self._fit_phi[-1]
        if len(c) == self._fit_points:  # the usual case: the points' spacing is fixed
            a2, a1, _ = self._fit_projection @ phases
        else:
            a2, a1, _ = np.polyfit((c - c[-1]) / fs, phases, 2)
        self._f_est = a1
        fc = a1 + 2 * a2 * (self._processed + 0.5 * self.frame - c[-1]) / fs
        # A slew limit at the fastest speed change expected: noise in a weak harmonic's phase must
        # not throw the oscillator off the band.
        slew = self.max_acceleration * self.order * self.frame / fs
        fc = min(max(fc, self._fc - slew), self._fc + slew)
        if not 0 < fc < 0.5 * fs - 1.5 * self.bandwidth:
            self._lose()
            return
        self._fc = fc

    def _phase_points(self, centres: np.ndarray, y: np.ndarray, oscillator: np.ndarray) -> None:
        level = float(np.mean(np.abs(y)))
        if self._amplitude is None:
            self._amplitude = level
        elif level < 0.1 * self._amplitude:  # the harmonic is gone (-20 dB): the lock is lost
            self._lose()
            return
        else:  # follows slow changes of the harmonic's level (load, speed)
            self._amplitude = 0.9 * self._amplitude + 0.1 * level
        phi = oscillator + self._unwrap(np.angle(y) / (2 * np.pi), "_residual")
        if self._zero is None:  # the first angle known: revolution 0 starts here
            self._zero = float(phi[0])
            self._free_until = int(centres[0])
            self._last_rev = 0.0
        self._points_c += centres.tolist()
        self._points_phi += phi.tolist()

    def _lose(self) -> None:
        """The harmonic is lost: what has an angle goes out with its pulses, the rest without; the
        search starts again after the samples already processed."""
        self.counters["losses"] += 1
        self._mode = "searching"
        self._f_est = None
        self._free_until = self._processed

    # -- output ---------------------------------------------------------------------------------

    def _emit(self) -> list[DerivedTachSegment]:
        out = []
        points = self._points_c
        # Free samples (no angle) before the first angle of a lock, or after a failed search.
        if self._free_until > self._emit_next and (not points or self._free_until <= points[0]):
            out.append(self._segment(self._free_until))
        if points:
            out += self._emit_locked(final=self._mode == "searching")
            if self._mode == "searching":
                self._points_c, self._points_phi = [], []
        # After a lost lock: what was processed without an angle.
        if self._free_until > self._emit_next:
            out.append(self._segment(self._free_until))
        return out

    def _emit_locked(self, final: bool) -> list[DerivedTachSegment]:
        """The samples up to the last phase point (to it inclusive when ``final``), with their pulses."""
        c = np.asarray(self._points_c, dtype=np.float64)
        phi = np.asarray(self._points_phi)
        end = int(c[-1]) + (1 if final else 0)
        if end <= self._emit_next:
            return []
        n = np.arange(self._emit_next, end)
        theta = (np.interp(n, c, phi) - self._zero) / self.order
        whole = np.floor(theta + 1e-9)
        pulses = n[np.diff(np.concatenate([[self._last_rev], whole])) > 0]
        self._last_rev = float(whole[-1])
        self.counters["pulses"] += len(pulses)
        segment = self._segment(end, pulses=pulses, angle=theta)
        # The last point stays as the anchor of the next interpolation.
        self._points_c, self._points_phi = self._points_c[-1:], self._points_phi[-1:]
        return [segment]

    def _segment(self, end: int, pulses: np.ndarray = _NO_PULSES, angle: np.ndarray | None = None) -> DerivedTachSegment:
        begin = self._emit_next
        samples = self._buffer[begin - self._buffer_start : end - self._buffer_start]
        self._emit_next = end
        keep = min(self._emit_next, self._processed) - self._buffer_start
        self._buffer = self._buffer[keep:]
        self._buffer_start += keep
        return DerivedTachSegment(begin, samples.copy(), pulses.astype(np.int64) if len(pulses) else _NO_PULSES, angle)

    def _reset(self, first_index: int | None) -> None:
        self._mode = "searching"
        self._next = first_index
        start = 0 if first_index is None else first_index
        self._buffer = np.zeros(0)
        self._buffer_start = start
        self._processed = start
        self._emit_next = start
        self._free_until = start  # samples before this go out without an angle
        self._points_c, self._points_phi = [], []
        self._f_est = None
        self.last_snr = None

    # -- state ----------------------------------------------------------------------------------

    def settings(self) -> dict:
        """The constructor's arguments (JSON-ready)."""
        return {"sample_rate": self.sample_rate, "teeth": self.teeth, "shaft_hz": self.shaft_hz,
                "harmonic": self.harmonic, "bandwidth": self.bandwidth, "speed_range": self.speed_range,
                "min_snr": self.min_snr, "acquire": self.acquire, "frame": self.frame,
                "max_acceleration": self.max_acceleration}

    def state(self) -> dict:
        """The whole tracker as JSON-ready data; :meth:`from_state` continues from it exactly."""
        locked = self._mode == "locked"

        def complex_list(z):
            return [z.real.tolist(), z.imag.tolist()]

        return {
            "version": STATE_VERSION,
            "settings": self.settings(),
            "counters": dict(self.counters),
            "mode": self._mode,
            "next": self._next,
            "buffer": self._buffer.tolist(),
            "buffer_start": self._buffer_start,
            "processed": self._processed,
            "emit_next": self._emit_next,
            "free_until": self._free_until,
            "points": [list(self._points_c), list(self._points_phi)],
            "f_est": self._f_est,
            "order": self.order,
            "harmonic_followed": self.harmonic_followed,
            "last_snr": self.last_snr,
            "lock": None if not locked and not self._points_c else {
                "grid": self._grid, "fc": self._fc, "psi": self._psi,
                "f_lock": self._f_lock,
                "hist_a": complex_list(self._hist_a), "hist_b": complex_list(self._hist_b),
                "hist_pa": self._hist_pa.tolist(), "hist_pb": self._hist_pb.tolist(),
                "outputs_a": self._outputs_a,
                "residual": self._residual, "residual_a": self._residual_a, "zero": self._zero, "amplitude": self._amplitude,
                "fit": [list(self._fit_c), list(self._fit_phi)],
                "last_rev": getattr(self, "_last_rev", 0.0),
            },
        }

    @classmethod
    def from_state(cls, state: dict) -> TachlessTracker:
        """Restore a tracker saved with :meth:`state`."""
        try:
            if state["version"] != STATE_VERSION:
                raise StateError(f"tracker state version {state['version']!r}, expected {STATE_VERSION}")
            t = cls(**state["settings"])
            t.counters = {k: int(v) for k, v in state["counters"].items()}
            t._mode = state["mode"]
            t._next = None if state["next"] is None else int(state["next"])
            t._buffer = np.asarray(state["buffer"], dtype=np.float64)
            t._buffer_start = int(state["buffer_start"])
            t._processed = int(state["processed"])
            t._emit_next = int(state["emit_next"])
            t._free_until = int(state["free_until"])
            t._points_c = [int(c) for c in state["points"][0]]
            t._points_phi = [float(p) for p in state["points"][1]]
            t._f_est = state["f_est"]
            t.order = int(state["order"])
            t.harmonic_followed = state["harmonic_followed"]
            t.last_snr = state["last_snr"]
            lock = state["lock"]
            if lock is not None:
                t._grid = int(lock["grid"])
                t._fc = float(lock["fc"])
                t._psi = float(lock["psi"])
                t._hist_a = np.asarray(lock["hist_a"][0]) + 1j * np.asarray(lock["hist_a"][1])
                t._hist_b = np.asarray(lock["hist_b"][0]) + 1j * np.asarray(lock["hist_b"][1])
                t._f_lock = float(lock["f_lock"])
                t._hist_pa = np.asarray(lock["hist_pa"], dtype=np.float64)
                t._hist_pb = np.asarray(lock["hist_pb"], dtype=np.float64)
                t._outputs_a = int(lock["outputs_a"])
                t._residual = lock["residual"]
                t._residual_a = lock["residual_a"]
                t._zero = lock["zero"]
                t._amplitude = lock["amplitude"]
                t._fit_c = [int(c) for c in lock["fit"][0]]
                t._fit_phi = [float(p) for p in lock["fit"][1]]
                t._last_rev = float(lock["last_rev"])
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            if isinstance(exc, StateError):
                raise
            raise StateError(f"not a TachlessTracker state (missing or bad {exc})") from None
        return t
