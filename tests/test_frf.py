"""Frequency response estimated from a log (shakecli.metrics.frf, shakecli.metrics.matfile).

The logs are made here with ``scipy.signal.lsim`` through a known second-order system, so the
answer is known by construction. Provenance of every reference number: tests/data/README.md,
section "Frequency response estimated from a log".
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import scipy.io as sio
from scipy import signal as ss

from shakecli.errors import DataError, OptionError, ShakeInputError
from shakecli.metrics import bandwidth_3db, bandwidth_90deg, resonance
from shakecli.metrics.frf import (
    FRF_MIN_COHERENCE,
    check_uniform,
    default_nperseg,
    frf_figures,
    frf_table,
    h1_estimate,
)
from shakecli.metrics.matfile import mat_to_frame, read_mat

#: the system: w_n^2 / (s^2 + 2 zeta w_n s + w_n^2)
F_N = 40.0
WN = 2 * math.pi * F_N
ZETA = 0.2
FS = 2000.0
DURATION_S = 60.0
SYS = ss.lti([WN**2], [1.0, 2 * ZETA * WN, WN**2])
#: analytic figures of the continuous system (Ogata; tests/data/README.md)
F_RES = F_N * math.sqrt(1 - 2 * ZETA**2)
PEAK_DB = 20 * math.log10(1 / (2 * ZETA * math.sqrt(1 - ZETA**2)))
_A = 1 - 2 * ZETA**2
F_3DB = F_N * math.sqrt(_A + math.sqrt(_A**2 - 1 + 10**0.3))
F_90 = F_N
#: output noise of the "clean" log, relative to the output RMS (a 14-bit converter's level)
SMALL_NOISE = 3e-5
#: output noise of the "noisy" log: coherence 0.5 near 565 Hz
NOISE = 1e-2


def h_continuous(f):
    s = 2j * np.pi * np.asarray(f, dtype=float)
    return WN**2 / (s**2 + 2 * ZETA * WN * s + WN**2)


def h_sampled(f, fs=FS):
    """The exact response of the sampled system lsim simulates: lsim interpolates the input
    linearly between samples, which is the first-order-hold (triangle) equivalent."""
    a, b, c, d = ss.tf2ss(SYS.num, SYS.den)
    ad, bd, cd, dd, _ = ss.cont2discrete((a, b, c, d), 1 / fs, method="foh")
    num, den = ss.ss2tf(ad, bd, cd, dd)
    _, h = ss.freqz(num[0], den, worN=np.asarray(f, dtype=float), fs=fs)
    return h


def lsim_log(seed, noise_rel, duration=DURATION_S, fs=FS):
    rng = np.random.default_rng(seed)
    n = int(round(duration * fs))
    t = np.arange(n) / fs
    u = rng.standard_normal(n)
    _, y, _ = ss.lsim(SYS, u, t)
    sigma_n = noise_rel * float(np.std(y))
    return t, u, y + sigma_n * rng.standard_normal(n), sigma_n


@pytest.fixture(scope="module")
def clean_log():
    return lsim_log(7, SMALL_NOISE)


@pytest.fixture(scope="module")
def clean_estimate(clean_log):
    t, u, y, _ = clean_log
    return h1_estimate(u, y, check_uniform(t))


def _errors(est, href):
    ratio = est.H / href
    return 20 * np.log10(np.abs(ratio)), np.degrees(np.angle(ratio))


# ---------------------------------------------------------------------------------------------
# the estimate against the known system
# ---------------------------------------------------------------------------------------------
def test_defaults_give_eight_averages_or_more_at_half_overlap(clean_estimate):
    est = clean_estimate
    assert (est.nperseg, est.noverlap, est.n_averages) == (16384, 8192, 13)
    assert est.window == "hann" and est.detrend == "constant"
    assert est.fs_hz == pytest.approx(FS, rel=1e-12)
    assert est.f_hz[0] == pytest.approx(FS / 16384) and est.f_hz[-1] == pytest.approx(FS / 2)
    # the rule: the longest power of two with >= 8 segments, at least 256
    assert [default_nperseg(n) for n in (300, 1151, 1152, 4607, 4608, 120000)] == [256, 256, 256, 512, 1024, 16384]
    for n in (1152, 4608, 9999, 120000, 3_000_000):
        p = default_nperseg(n)
        assert (n - p // 2) // (p // 2) >= 8 > (n - p) // p  # 8 averages at p, fewer than 8 at 2p


def test_h1_of_an_lsim_log_matches_the_sampled_system(clean_estimate):
    """Within 0.2 dB and 1 deg wherever the coherence exceeds 0.95, below 0.4 fs."""
    est = clean_estimate
    band = (est.f_hz <= 0.4 * FS) & (est.coherence > 0.95)
    assert np.count_nonzero(band) == np.count_nonzero(est.f_hz <= 0.4 * FS) == 6553  # all of it is coherent
    ddb, ddeg = _errors(est, h_sampled(est.f_hz))
    assert np.max(np.abs(ddb[band])) < 0.2  # measured 0.040 dB
    assert np.max(np.abs(ddeg[band])) < 1.0  # measured 0.40 deg
    # the continuous response agrees too where the input's linear interpolation does not matter
    low = band & (est.f_hz <= 0.05 * FS)
    cdb, cdeg = _errors(est, h_continuous(est.f_hz))
    assert np.max(np.abs(cdb[low])) < 0.2 and np.max(np.abs(cdeg[low])) < 1.0
    # and the phase column is the estimate's, unwrapped: about -180 deg well above the resonance
    assert est.phase_deg[0] == pytest.approx(0.0, abs=1.0)
    i500 = int(np.argmin(np.abs(est.f_hz - 500)))
    assert est.phase_deg[i500] == pytest.approx(np.degrees(np.angle(h_sampled(500.0))) % -360, abs=1.0)


def test_figures_of_the_estimate_are_the_analytic_ones(clean_estimate):
    est = clean_estimate
    fig = frf_figures(est)
    assert fig.min_coherence == FRF_MIN_COHERENCE == 0.9
    assert abs(fig.resonance_hz / F_RES - 1) < 0.02  # measured 0.9 % (a flat peak: ζ = 0.2)
    assert fig.peak_db == pytest.approx(PEAK_DB, abs=0.2)
    assert fig.bandwidth_3db_hz == pytest.approx(F_3DB, rel=0.01)
    assert fig.bandwidth_90deg_hz == pytest.approx(F_90, rel=0.01)
    assert fig.coherent_bins == est.f_hz.size  # the clean log is coherent up to fs/2
    # the same code as the data-side figures of shakecli.metrics
    m = est.coherence >= 0.9
    assert (fig.resonance_hz, fig.peak_db) == resonance(est.f_hz[m], est.H[m])
    assert fig.bandwidth_3db_hz == bandwidth_3db(est.f_hz[m], est.H[m], ref="dc")
    assert fig.bandwidth_90deg_hz == bandwidth_90deg(est.f_hz[m], est.H[m])
    assert fig == est.figures()
    assert set(fig.to_dict()) == {"resonance_hz", "peak_db", "bandwidth_3db_hz", "bandwidth_90deg_hz"}


@pytest.mark.slow
def test_h1_of_a_band_limited_log_matches_the_continuous_response():
    """A band-limited input (what an anti-aliased log holds) simulated 10x faster and sampled:
    the estimate is the continuous response to 0.2 dB / 1 deg up to 0.4 fs."""
    q = 10
    rng = np.random.default_rng(11)
    n = int(DURATION_S * FS)
    u_fine = ss.resample_poly(rng.standard_normal(n), q, 1)
    t_fine = np.arange(u_fine.size) / (q * FS)
    _, y_fine, _ = ss.lsim(SYS, u_fine, t_fine)
    u, y = u_fine[::q], y_fine[::q]
    y = y + SMALL_NOISE * np.std(y) * rng.standard_normal(y.size)
    est = h1_estimate(u, y, check_uniform(t_fine[::q]))
    band = (est.f_hz <= 0.4 * FS) & (est.coherence > 0.95)
    assert np.count_nonzero(band) == 6553
    ddb, ddeg = _errors(est, h_continuous(est.f_hz))
    assert np.max(np.abs(ddb[band])) < 0.2  # measured 0.068 dB
    assert np.max(np.abs(ddeg[band])) < 1.0  # measured 0.23 deg
    assert abs(est.figures().resonance_hz / F_RES - 1) < 0.02


def test_csd_convention_a_delay_is_a_phase_lag():
    """scipy's csd(u, y) averages conj(U) Y: a delayed copy must come out as a lag (negative
    phase), -360 f d / fs, at 0 dB."""
    fs, d = 1000.0, 5
    u = np.random.default_rng(3).standard_normal(60000)
    y = np.concatenate([np.zeros(d), u[:-d]])
    est = h1_estimate(u, y, fs)
    band = est.f_hz <= 0.4 * fs
    # (the d samples of each segment whose cause lies in the previous one scatter it a little)
    assert np.max(np.abs(est.gain_db[band])) < 0.05  # measured 0.026 dB
    np.testing.assert_allclose(est.phase_deg[band], -360.0 * est.f_hz[band] * d / fs, atol=0.5)  # measured 0.19 deg


# ---------------------------------------------------------------------------------------------
# coherence
# ---------------------------------------------------------------------------------------------
def test_coherence_is_one_for_noise_free_linear_data():
    t, u, y, _ = lsim_log(7, 0.0)
    est = h1_estimate(u, y, check_uniform(t))
    band = est.f_hz <= 0.4 * FS
    assert np.max(1 - est.coherence[band]) < 1e-3  # measured 5.3e-4 (segment edges; no noise at all)
    assert np.median(1 - est.coherence) < 1e-5


def test_coherence_with_output_noise_follows_the_snr_formula():
    """White input u and white output noise n: gamma^2 = |H|^2 s_u^2 / (|H|^2 s_u^2 + s_n^2),
    with the estimator's bias (1 - gamma^2)^2 / n_d, per bin within 6 sigma of the estimator's
    random error sqrt(2) (1 - gamma^2) |gamma| / sqrt(n_d) and within 0.03 on 16-bin averages."""
    t, u, y, sigma_n = lsim_log(7, NOISE)
    est = h1_estimate(u, y, check_uniform(t), nperseg=1024)
    assert est.n_averages == 233
    h2 = np.abs(h_sampled(est.f_hz)) ** 2 * np.var(u)
    g2 = h2 / (h2 + sigma_n**2)
    expected = g2 + (1 - g2) ** 2 / est.n_averages
    sigma = math.sqrt(2) * (1 - g2) * np.sqrt(g2) / math.sqrt(est.n_averages)
    # above the resonance, where the 2 Hz bins do not bias the estimate
    band = (est.f_hz >= 150) & (est.f_hz <= 900)
    assert g2[band].max() > 0.99 and g2[band].min() < 0.25  # the band spans the coherence range
    dev = est.coherence[band] - expected[band]
    assert np.max(np.abs(dev) / sigma[band]) < 6.0  # measured 3.7
    k = dev.size // 16 * 16
    assert np.max(np.abs(dev[:k].reshape(-1, 16).mean(axis=1))) < 0.03  # measured 0.020
    # noise lowers it (without noise it is 1 to 1e-3 here)
    assert np.min(est.coherence[band]) < 0.3


def test_h1_is_not_biased_by_output_noise():
    """Output noise spreads H1 (random error sqrt((1 - gamma^2) / (2 n_d gamma^2))) but does not
    bias it; an H2 = P_yy / P_yu would be 1/gamma^2 too high (+6 dB at gamma^2 = 0.5)."""
    t, u, y, sigma_n = lsim_log(7, NOISE)
    est = h1_estimate(u, y, check_uniform(t), nperseg=2048)
    href = h_sampled(est.f_hz)
    h2 = np.abs(href) ** 2 * np.var(u)
    g2 = h2 / (h2 + sigma_n**2)
    band = (est.f_hz >= 150) & (g2 > 0.2)
    rel = np.abs(est.H[band] / href[band] - 1)
    sigma = np.sqrt((1 - g2[band]) / (2 * est.n_averages * g2[band]))
    assert np.max(rel / sigma) < 6.0  # measured 3.8
    mid = band & (g2 > 0.4) & (g2 < 0.6)
    ddb, _ = _errors(est, href)
    assert np.count_nonzero(mid) > 50 and abs(np.mean(ddb[mid])) < 1.0  # measured -0.12 dB; H2: +2.2 to +4 dB


def test_figures_need_coherent_bins():
    rng = np.random.default_rng(5)
    u, y = rng.standard_normal(20000), rng.standard_normal(20000)  # unrelated
    fig = frf_figures(h1_estimate(u, y, 1000.0))
    assert fig.coherent_bins < 2 and math.isnan(fig.resonance_hz) and math.isnan(fig.bandwidth_3db_hz)
    assert "coherence >= 0.9" in fig.reason
    assert fig.to_dict() == dict.fromkeys(("resonance_hz", "peak_db", "bandwidth_3db_hz", "bandwidth_90deg_hz"))


def test_frf_table_columns(clean_estimate):
    tab = frf_table(clean_estimate)
    assert list(tab.columns) == ["frequency_hz", "gain_db", "phase_deg", "coherence"]
    assert len(tab) == clean_estimate.f_hz.size
    np.testing.assert_array_equal(tab["gain_db"].to_numpy(), clean_estimate.gain_db)
    np.testing.assert_array_equal(tab["frequency_hz"].to_numpy(), clean_estimate.f_hz)


# ---------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------
def test_check_uniform_gives_the_sample_rate():
    assert check_uniform(np.arange(1000) / 2000.0) == pytest.approx(2000.0, rel=1e-12)
    assert check_uniform(5.0 + np.arange(10) * 0.25) == pytest.approx(4.0, rel=1e-12)


def test_a_non_uniform_time_column_is_an_input_error():
    t = np.arange(1000) / 2000.0
    t[400:] += 0.1 / 2000.0  # one step 10 % long
    msg = r"not uniformly sampled: worst step 0\.00055 s at sample 400 against the mean step .*\(9\.99 % off; tolerance 1 %\)"
    with pytest.raises(DataError, match=msg) as ei:
        check_uniform(t)
    assert isinstance(ei.value, ShakeInputError) and ei.value.exit_code == 2
    # every step within 1 %, but the clock drifts off the grid by more than half a step
    t = np.cumsum(np.where(np.arange(1000) < 500, 0.995, 1.005)) / 2000.0
    with pytest.raises(DataError, match="off the uniform grid"):
        check_uniform(t)
    t = np.arange(10) / 100.0
    t[5] = t[4]
    with pytest.raises(DataError, match="not increasing at sample 5"):
        check_uniform(t)
    with pytest.raises(DataError, match="not finite at sample 2"):
        check_uniform([0.0, 1.0, np.nan, 3.0])


def test_bad_arguments_are_input_errors():
    u = np.random.default_rng(0).standard_normal(1000)
    with pytest.raises(DataError, match="same length"):
        h1_estimate(u, u[:-1], 100.0)
    with pytest.raises(DataError, match="need at least 384"):
        h1_estimate(u[:300], u[:300], 100.0)  # the default 256-sample segments, 2 averages
    with pytest.raises(OptionError, match="noverlap"):
        h1_estimate(u, u, 100.0, nperseg=128, noverlap=128)
    with pytest.raises(OptionError, match="window"):
        h1_estimate(u, u, 100.0, window="no-such-window")
    with pytest.raises(OptionError, match="fs"):
        h1_estimate(u, u, 0.0)
    with pytest.raises(DataError, match="input is constant"):
        h1_estimate(np.ones(1000), u, 100.0)


# ---------------------------------------------------------------------------------------------
# MAT-files
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def short_log():
    return lsim_log(13, SMALL_NOISE, duration=10.0)


def test_a_mat_file_gives_the_figures_of_its_arrays_and_of_a_csv(short_log, tmp_path):
    t, u, y, _ = short_log
    ref = h1_estimate(u, y, check_uniform(t))
    fig = ref.figures()
    assert abs(fig.resonance_hz / F_RES - 1) < 0.02

    path = tmp_path / "log.mat"
    sio.savemat(path, {"t": t[:, None], "u": u, "fs": FS, "note": "bench 3",
                       "table": {"y": y, "valve": {"current": u[:100]}}})
    data = read_mat(path)
    assert list(data) == ["t", "u", "table.y", "table.valve.current"]  # the scalar and the text are left out
    assert all(v.ndim == 1 and v.dtype == float for v in data.values())
    est = h1_estimate(data["u"], data["table.y"], check_uniform(data["t"]))
    np.testing.assert_array_equal(est.H, ref.H)
    assert est.figures() == fig

    frame = mat_to_frame(data, ["t", "u", "table.y"])
    assert list(frame.columns) == ["t", "u", "table.y"] and len(frame) == t.size
    csv = tmp_path / "log.csv"
    frame.to_csv(csv, index=False)
    back = pd.read_csv(csv)
    est_csv = h1_estimate(back["u"].to_numpy(), back["table.y"].to_numpy(), check_uniform(back["t"].to_numpy()))
    got, want = est_csv.figures().as_dict(), fig.as_dict()
    assert got.keys() == want.keys()
    for k, v in want.items():
        assert got[k] == (pytest.approx(v, rel=1e-9) if isinstance(v, float) else v), k


def test_mat_to_frame_names_the_mismatched_variables():
    with pytest.raises(DataError, match=r"different lengths \(t, u: 5 samples; y: 4 samples\)"):
        mat_to_frame({"t": np.arange(5.0), "u": np.zeros(5), "y": np.zeros(4)})
    with pytest.raises(DataError, match=r"no variable 'x' \(variables: t, u\)"):
        mat_to_frame({"t": np.arange(5.0), "u": np.zeros(5)}, ["t", "x"])


def _matlab_header(text: str) -> bytes:
    return text.encode("ascii").ljust(116, b" ") + b"\x00" * 8 + b"\x00\x02" + b"IM"


def test_a_v73_mat_file_is_a_clear_input_error(tmp_path):
    v73 = tmp_path / "v73.mat"
    head = _matlab_header("MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 .")
    v73.write_bytes(head.ljust(512, b"\x00") + b"\x89HDF\r\n\x1a\n" + b"\x00" * 64)
    with pytest.raises(DataError, match=r"v7\.3 \(HDF5\).*'-v7'.*h5py") as ei:
        read_mat(v73)
    assert ei.value.exit_code == 2
    # the HDF5 signature alone is enough
    sig_only = tmp_path / "sig.mat"
    sig_only.write_bytes(_matlab_header("MATLAB 5.0 MAT-file").ljust(512, b"\x00") + b"\x89HDF\r\n\x1a\n" + b"\x00" * 64)
    with pytest.raises(DataError, match=r"v7\.3"):
        read_mat(sig_only)


def test_other_bad_mat_files(tmp_path):
    with pytest.raises(DataError, match="no such file"):
        read_mat(tmp_path / "missing.mat")
    junk = tmp_path / "junk.mat"
    junk.write_bytes(b"t,u,y\n0,1,2\n" * 20)
    with pytest.raises(DataError, match="cannot read as a MAT-file"):
        read_mat(junk)
    empty = tmp_path / "scalars.mat"
    sio.savemat(empty, {"fs": 2000.0, "name": "x"})
    with pytest.raises(DataError, match=r"no numeric vector.*\(variables: fs, name\)"):
        read_mat(empty)
