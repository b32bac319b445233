"""clean_matte's keep_near_px: a piece the key cut off a player by a pixel stays, a lone speck goes;
keep_supported: what stands on nothing (the crowd above the far boards) goes, a head cut off its
player stays."""

import numpy as np
import pytest

from workbench.capture.keying import KeyingParams
from workbench.capture.keying.cleaning import clean_matte, keep_supported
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


def test_keep_supported_drops_what_stands_on_nothing():
    """Rows 40 and below are the image of the grass up to the support height: a player's
    legs reach them, a patch of the crowd 20 rows above does not and goes; the player's head,
    cut off by two rows, stays with reach 3 and goes with reach 1."""
    m = np.zeros((80, 100), bool)
    m[30:60, 10:20] = True          # a player, his feet on the grass
    m[25:28, 12:18] = True          # his head, two rows above his shoulders
    m[5:12, 60:75] = True           # crowd keyed above the far boards
    m[50:58, 80:84] = True          # a second player, wholly on the grass
    support = np.zeros_like(m)
    support[40:] = True
    out = keep_supported(m, support, reach_px=3)
    assert out[30:60, 10:20].all() and out[50:58, 80:84].all() and out[25:28, 12:18].all()
    assert not out[5:12, 60:75].any()
    assert (out & ~m).sum() == 0 and (m & ~out).sum() == 7 * 15
    short = keep_supported(m, support, reach_px=1)
    assert not short[25:28, 12:18].any() and short[30:60, 10:20].all()
    # no support given, or everything supported: the same matte back
    assert keep_supported(m, None, 3) is m
    assert keep_supported(m, np.ones_like(m), 3) is m
    assert not keep_supported(np.zeros_like(m), support, 3).any()
    # read as bool: a 0/255 matte and a 0/1 support give the same
    same = keep_supported(m.astype(np.uint8) * 255, support.astype(np.uint8), 3)
    assert same.dtype == bool and np.array_equal(same, out)
    with pytest.raises(DataError, match="support has shape"):
        keep_supported(m, support[:40], 3, source="cam07 frame 3")
    with pytest.raises(DataError, match="matte has shape"):
        keep_supported(m[None], support, 3)


def test_keep_supported_many_pieces_as_few():
    """Over 32 unsupported pieces the whole image is labelled at once, under 32 piece by
    piece: the same rule either way. Pieces 2 px from a supported player stay (reach 2),
    pieces in the sky go."""
    def scene(n_sky):
        m = np.zeros((200, 400), bool)
        support = np.zeros_like(m)
        support[150:] = True
        m[100:160, 10:390] = True                # a wall of players on the grass
        near = [(97, x) for x in range(12, 380, 12)]          # 31 pieces 2 rows above them
        sky = [(10 + 8 * (k // 40), 10 + 9 * (k % 40)) for k in range(n_sky)]
        for y, x in near + sky:
            m[y:y + 2, x:x + 2] = True
        return m, support, near, sky

    for n_sky in (1, 40):                        # 32 and 71 pieces that stand on nothing
        m, support, near, sky = scene(n_sky)
        out = keep_supported(m, support, 2)
        assert out[100:160, 10:390].all()
        assert all(out[y:y + 2, x:x + 2].all() for y, x in near)
        assert not any(out[y:y + 2, x:x + 2].any() for y, x in sky)
        assert (out & ~m).sum() == 0
        # reach 1 does not bridge the one-row gap
        assert not any(keep_supported(m, support, 1)[y:y + 2, x:x + 2].any() for y, x in near)


@pytest.mark.parametrize("name", ["support_height_m", "support_margin"])
def test_support_params_are_checked(name):
    with pytest.raises(DataError, match=name):
        KeyingParams(**{name: -0.1})
    with pytest.raises(DataError, match=name):
        KeyingParams(**{name: float("nan")})
