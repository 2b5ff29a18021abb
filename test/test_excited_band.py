"""The excited band of a record's input from its spectrum (core/signals/excited_band.py), against closed forms."""
import numpy as np
import pytest
from scipy import signal

from ifir_ros.core.signals import excited_band
from ifir_ros.core.signals.excited_band import input_band, record_band
from ifir_ros.core.probe_data import ProbeData

TS = 0.001
PERIOD = 6.28          # s: the paper probe's base period, lines at k 2 pi / PERIOD
NOISE = 1e-3           # white input noise [units of u], the floor


def multisine(seconds, harmonics, amplitude=1.0, noise=NOISE, seed=0, ts=TS):
    t = np.arange(int(round(seconds / ts))) * ts
    w = 2 * np.pi / PERIOD * np.asarray(harmonics, float)
    rng = np.random.default_rng(seed)
    u = amplitude * np.sin(np.outer(t, w) + rng.uniform(0, 2 * np.pi, w.size)).sum(axis=1)
    return u + noise * rng.standard_normal(t.size), w


def resolution(seconds=excited_band.WINDOW_SECONDS):
    return 2 * np.pi / seconds


def test_a_multisine_gives_its_top_line_to_the_bin_resolution():
    u, w = multisine(120.0, range(1, 11))
    band = input_band(u, TS)
    assert band.source == 'spectrum'
    assert band.resolution_rad_s == pytest.approx(resolution())
    assert abs(band.edge_rad_s - w.max()) <= 0.5 * band.resolution_rad_s


def test_the_same_lines_at_the_controller_rate_give_the_same_edge():
    """The band is in rad/s at the record's own ts: a 5-sample mean (the runtime's 200 Hz
    resampling) moves nothing."""
    u, w = multisine(120.0, [1, 3, 7, 20, 45])
    raw = input_band(u, TS)
    slow = input_band(u.reshape(-1, 5).mean(axis=1), 5 * TS)
    assert abs(raw.edge_rad_s - w.max()) <= 0.5 * raw.resolution_rad_s
    assert slow.edge_rad_s == pytest.approx(raw.edge_rad_s)


def test_segments_and_channels_each_count():
    """Two segments that excite different lines, and a second channel with a lower top line: each
    channel's edge is its highest line over every segment, the record's the lowest channel's."""
    a, wa = multisine(60.0, [1, 2, 3], seed=1)
    b, wb = multisine(60.0, [5, 30], seed=2)
    c, wc = multisine(120.0, [2, 4, 8], seed=3)
    u = np.column_stack([np.concatenate([a, b]), c])
    band = input_band(u, TS, segments=[0, a.size])
    assert abs(band.channel_edges[0] - wb.max()) <= 0.5 * band.resolution_rad_s
    assert abs(band.channel_edges[1] - wc.max()) <= 0.5 * band.resolution_rad_s
    assert band.edge_rad_s == band.channel_edges[1]
    # A window never spans the boundary: the first segment alone is 20 s windows of its own lines.
    first = input_band(a, TS)
    assert abs(first.edge_rad_s - wa.max()) <= 0.5 * first.resolution_rad_s


ORDER = 8           # Butterworth order of the band-limited noise
CUTOFF = 40.0       # rad/s


def test_white_noise_through_a_low_pass_gives_the_closed_form_crossing():
    """White noise of one-sided density S0 through an order-n Butterworth, beside a floor N0: the
    spectrum is S0 |H|^2 + N0, and the edge is where it falls to the threshold, factor x N0, or to
    DYNAMIC_RANGE x S0, whichever comes first; for the analogue prototype
    (w / wc)^(2n) = S0 / min(...) - 1, so the edge lies within [wc, wc (S0 / N0)^(1/2n)]: here
    1.0 to 1.78 times the cut-off (S0 / N0 = 1e4)."""
    rng = np.random.default_rng(4)
    n = int(180.0 / TS)
    sos = signal.butter(ORDER, CUTOFF, fs=2 * np.pi / TS, output='sos')
    drive, floor = 1.0, 1e-2
    u = signal.sosfilt(sos, drive * rng.standard_normal(n)) + floor * rng.standard_normal(n)
    band = input_band(u, TS)
    s0, n0 = 2 * drive ** 2 * TS, 2 * floor ** 2 * TS        # one-sided densities per Hz
    level = max(band.factor * n0, excited_band.DYNAMIC_RANGE * s0) - n0
    w = np.linspace(CUTOFF, 4 * CUTOFF, 20000)
    _, h = signal.sosfreqz(sos, worN=w, fs=2 * np.pi / TS)
    crossing = w[np.flatnonzero(s0 * np.abs(h) ** 2 > level)[-1]]
    tolerance = 0.03 * crossing + (excited_band.MAIN_LOBE_BINS + 1) * band.resolution_rad_s
    assert abs(band.edge_rad_s - crossing) <= tolerance
    assert CUTOFF <= band.edge_rad_s <= CUTOFF * (s0 / n0) ** (1 / (2 * ORDER))


@pytest.mark.parametrize('seed', range(8))
def test_noise_of_the_floor_alone_has_no_excited_band(seed):
    u = NOISE * np.random.default_rng(seed).standard_normal((int(60.0 / TS), 2))
    band = input_band(u, TS)
    assert band.edge_rad_s is None and band.channel_edges == (None, None)


def test_a_ramp_is_no_excitation_and_an_offset_neither():
    """Each window's linear trend is removed: a ramp plus an offset leaves the floor alone."""
    t = np.arange(int(60.0 / TS)) * TS
    u = 3.0 + 0.5 * t + NOISE * np.random.default_rng(5).standard_normal(t.size)
    assert input_band(u, TS).edge_rad_s is None


@pytest.mark.parametrize('trend', ['constant', 'ramp'])
def test_a_noise_free_trend_is_no_band_and_a_faint_line_on_it_is(trend):
    """Without noise a trend leaves round-off alone after its removal, which is no band; a line
    10^-9 of the trend's size on it is found, at its frequency."""
    t = np.arange(int(60.0 / TS)) * TS
    u = 5.0 + (0.7 if trend == 'ramp' else 0.0) * t
    assert input_band(u, TS).edge_rad_s is None
    band = input_band(u + 1e-9 * np.sin(3.0 * t), TS)
    assert band.edge_rad_s == pytest.approx(3.0, abs=0.5 * band.resolution_rad_s)


def test_a_record_too_short_for_a_window_has_no_band_and_says_why():
    starts = list(range(0, 600, 50))                   # twelve segments of 50 samples
    band = input_band(np.ones((600, 2)), TS, segments=starts)
    assert band.edge_rad_s is None and band.to_dict()['reason'].startswith('no segment holds')


def test_steps_excite_only_the_low_band_whatever_their_height():
    """A step's spectrum falls as 1 / w^2 from its lowest bins: against the floor a higher step
    reaches higher, until its spectrum has fallen by DYNAMIC_RANGE from its peak first; from there
    on the edge no longer moves with the height (a pure 1 / w^2 falls 30 dB in 1.5 decades)."""
    t = np.arange(int(120.0 / TS)) * TS
    noise = NOISE * np.random.default_rng(6).standard_normal(t.size)
    steps = (((t - 5.0) % 20.0) < 10.0).astype(float)       # one symmetric pulse per 20 s window
    edges = [input_band(h * steps + noise, TS).edge_rad_s for h in (1e-3, 2e-3, 1e-2, 1e-1, 1.0)]
    assert edges[0] < edges[1] < edges[2]                    # the floor limits: higher reaches higher
    assert edges[3] == pytest.approx(edges[2], abs=2 * resolution())     # the dynamic range limits
    assert edges[4] == pytest.approx(edges[2], abs=2 * resolution())
    assert edges[2] < 30 * resolution()


def test_a_record_with_its_lines_takes_them_from_the_metadata():
    u, w = multisine(30.0, [1, 2, 3])
    meta = {'excitation': {'frequencies_rad_s': [1.0, 50.0]}}
    named = record_band(ProbeData(u=u[:, None], y=u[:, None], ts=TS, meta=meta))
    assert (named.source, named.edge_rad_s) == ('metadata', 50.0)
    assert named.to_dict() == {'source': 'metadata', 'edge_rad_s': 50.0}
    bare = record_band(ProbeData(u=u[:, None], y=u[:, None], ts=TS, meta={}))
    assert bare.source == 'spectrum' and abs(bare.edge_rad_s - w.max()) <= 0.5 * bare.resolution_rad_s


def test_threshold_follows_the_chi_square_law_of_few_windows():
    """One window: a noise bin is exponential, exceeding x times its median with probability
    2^-x; over B bins the false-alarm level is log2(B / p)."""
    bins, p = 10000, excited_band.FALSE_ALARM
    assert excited_band.threshold_factor(1, bins) == pytest.approx(np.log2(bins / p), rel=1e-6)
    assert excited_band.threshold_factor(50, bins) == excited_band.MIN_FACTOR
