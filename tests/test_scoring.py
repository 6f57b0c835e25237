import numpy as np
import pytest

from ctc_gym.scoring import METRICS, PRIMARY, episode_metrics, summarize


def _series(T=1000, h=0.01):
    t = np.arange(1, T + 1) * h
    return t, dict(
        x2_error=np.zeros(T),
        x1=np.zeros(T),
        x1_ref=np.zeros(T),
        psi=np.zeros(T),
        psi_ref=np.zeros(T),
        force=np.zeros(T),
        force_ref=np.zeros(T),
        saturated=np.zeros(T, dtype=bool),
        constraint_residual=np.zeros(T),
    )


def test_known_answers_on_synthetic_signals():
    t, s = _series()
    s["x2_error"] = 0.003 * np.sin(2 * np.pi * t)  # RMS of a sine = amplitude / sqrt(2)
    s["x1"] = np.full_like(t, 0.5)
    s["x1_ref"] = np.full_like(t, 0.498)  # constant 2 mm offset
    s["psi"] = np.full_like(t, np.pi - 0.001)
    s["psi_ref"] = np.full_like(t, -np.pi + 0.001)  # 2 mrad apart across the ±π cut
    s["force"] = np.where(t <= 5.0, 2.0, 0.0)  # 2 N for 5 s
    s["force"][700] = -1500.0  # one spike: it barely moves the RMS-type scores, the peak shows it
    s["force_ref"][700] = 0.5
    s["saturated"] = t <= 2.5
    s["constraint_residual"][10] = 3e-9
    m = episode_metrics(0.01, **s)
    assert set(m) == set(METRICS)
    assert m[PRIMARY] == pytest.approx(3.0 / np.sqrt(2), rel=1e-6)
    assert m["max_x2_error_mm"] == pytest.approx(3.0, rel=1e-3)
    assert m["rms_x1_error_mm"] == pytest.approx(2.0) and m["max_x1_error_mm"] == pytest.approx(2.0)
    assert m["rms_psi_error_mrad"] == pytest.approx(2.0, rel=1e-6)
    assert m["effort_N2s"] == pytest.approx(4.0 * 5.0 + 1500.0**2 * 0.01)
    assert m["rms_force_error_N"] == pytest.approx(np.sqrt((4 * 500 + 1500.5**2) / 1000))
    assert m["max_force_N"] == 1500.0 and m["max_force_error_N"] == 1500.5
    assert m["saturated_fraction"] == pytest.approx(0.25)
    assert m["max_constraint_residual_m"] == 3e-9 and m["steps"] == 1000


def test_summarize_mean_and_std():
    eps = [{"a": 1.0}, {"a": 3.0}]
    assert summarize(eps) == {"a": {"mean": 2.0, "std": 1.0, "max": 3.0}}
    with pytest.raises(ValueError):
        summarize([])


def test_mismatched_lengths_raise():
    _, s = _series()
    s["x1"] = s["x1"][:-1]
    with pytest.raises(ValueError, match="same length"):
        episode_metrics(0.01, **s)
