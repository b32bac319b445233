"""clean_matte's keep_near_px: a piece the key cut off a player by a pixel stays, a lone speck goes."""

import numpy as np

from workbench.capture.keying import KeyingParams
from workbench.capture.keying.cleaning import clean_matte
from workbench.errors import DataError


def _scene():
    m = np.zeros((40, 60), bool)
    m[5:25, 10:16] = True          # a far player, 20 x 6 px
    m[26:29, 12:14] = True         # his boot, 6 px, one row of background between
    m[30:33, 40:42] = True         # a speck of 6 px, far from anyone
    return m


def test_keep_near_keeps_a_cut_off_boot_and_drops_a_lone_speck():
    m = _scene()
    plain = clean_matte(m, min_area_px=10, max_hole_px=10)
    assert not plain[26:29, 12:14].any() and not plain[30:33, 40:42].any()
    near = clean_matte(m, min_area_px=10, max_hole_px=10, keep_near_px=2)
    assert near[26:29, 12:14].all(), "the boot 2 px below the player comes back"
    assert not near[30:33, 40:42].any(), "the lone speck stays removed"
    assert (near & ~m).sum() == 0 and (near[5:25, 10:16]).all()
    # one pixel of reach does not bridge the two-pixel step from the body to the boot
    assert not clean_matte(m, min_area_px=10, max_hole_px=10, keep_near_px=1)[26:29, 12:14].any()


def test_keep_near_px_is_checked():
    try:
        KeyingParams(keep_near_px=-1)
    except DataError as e:
        assert "keep_near_px" in str(e)
    else:
        raise AssertionError("a negative keep_near_px was accepted")
