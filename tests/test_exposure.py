"""Exposure and lighting design against the tyre paper's hand-worked numbers (Eq. 8 and 9)."""
import numpy as np
import pytest

from pcstrain.design.exposure import exposure_time, lighting_power, motion_blur, pixel_footprint, shutter_time
from pcstrain.errors import InputError


def test_paper_rig_footprint_shutter_and_power():
    # Eq. 8: 4.8 um pixels, 230.8 mm away, 3.5 mm lens, pan 1.0332 rad -> X = 3.64e-4 m.
    X = pixel_footprint(4.8e-3, 230.8, 3.5, 1.0332)
    assert X == pytest.approx(0.364, abs=5e-4)
    # 40 km/h, one pixel of blur: t = X / v = 32.8 us; Eq. 9: P = 0.0082 / t = 250 W.
    t = shutter_time(X, 40.0)
    assert t == pytest.approx(3.64e-4 / (40 / 3.6), rel=2e-3)
    assert lighting_power(t) == pytest.approx(250.0, abs=1.0)
    # The paper's 300 W of LEDs then allow 27 us, and blur at that shutter stays under a pixel.
    assert exposure_time(300.0) == pytest.approx(0.0082 / 300)
    assert motion_blur(exposure_time(300.0), 40.0, X) == pytest.approx(250.3 / 300, rel=2e-3)
    assert motion_blur(t, 40.0, X) == pytest.approx(1.0)


def test_footprint_grows_with_pan_and_distance():
    assert pixel_footprint(4.8e-3, 230.8, 3.5) == pytest.approx(4.8e-3 * 230.8 / 3.5)
    assert pixel_footprint(4.8e-3, 461.6, 3.5, 1.0) == pytest.approx(2 * pixel_footprint(4.8e-3, 230.8, 3.5, 1.0))
    assert pixel_footprint(4.8e-3, 230.8, 3.5, 1.2) > pixel_footprint(4.8e-3, 230.8, 3.5, 0.6)


@pytest.mark.parametrize("call, name", [(lambda: pixel_footprint(0, 230, 3.5), "pixel_pitch_mm"),
                                        (lambda: pixel_footprint(4.8e-3, 230, 3.5, np.pi), "pan_rad"),
                                        (lambda: shutter_time(0.36, -40), "speed_kmh"),
                                        (lambda: lighting_power(float("nan")), "shutter_s")])
def test_bad_values_name_the_parameter(call, name):
    with pytest.raises(InputError, match=name):
        call()
