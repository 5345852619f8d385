"""Computed order tracking against signals with known orders."""
import numpy as np
import pytest

from gearbox.core.order_tracking import order_map, revolutions


def test_a_run_up_order_is_a_sharp_line_with_its_amplitude():
    # linear run-up 5 -> 50 Hz over 4 s, sampled at 10 kHz; order 27 of amplitude 2 and
    # order 3.5 of amplitude 0.5
    t = np.arange(0, 4.0, 1e-4)
    f = 5.0 + (50.0 - 5.0) * t / 4.0
    rev = 5.0 * t + 0.5 * (45.0 / 4.0) * t ** 2
    assert np.allclose(revolutions(t, f), rev, atol=1e-9)
    x = 2.0 * np.cos(2 * np.pi * 27 * rev) + 0.5 * np.sin(2 * np.pi * 3.5 * rev)
    speeds, orders, amp = order_map(t, f, x, revs_per_window=8, samples_per_rev=256)
    assert speeds[0] < 12 and speeds[-1] > 45
    i27, i35 = np.argmin(abs(orders - 27)), np.argmin(abs(orders - 3.5))
    # order 27 at 50 Hz is 7.4 time samples per cycle: the interpolation loses < 0.5 % there
    assert np.allclose(amp[:, i27], 2.0, rtol=5e-3)
    assert np.allclose(amp[:, i35], 0.5, rtol=2e-3)
    # elsewhere (beyond the Hann main lobe) nothing: no smearing with speed
    far = (abs(orders - 27) > 0.3) & (abs(orders - 3.5) > 0.3)
    assert np.nanmax(amp[:, far]) < 3e-3     # below -56 dB of the order-27 line


def test_orders_above_the_time_sampling_limit_are_not_reported():
    t = np.arange(0, 1.0, 1e-3)                    # 1 kHz: Nyquist 500 Hz
    f = np.full_like(t, 20.0)
    x = np.cos(2 * np.pi * 20 * t * 5)
    _, orders, amp = order_map(t, f, x, revs_per_window=4, samples_per_rev=128)
    assert np.all(np.isnan(amp[:, orders > 25.0 + 1e-9]))
    assert np.nanmax(amp[:, np.argmin(abs(orders - 5))]) == pytest.approx(1.0, rel=1e-2)
