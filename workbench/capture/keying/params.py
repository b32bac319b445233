"""Keying parameters (:class:`KeyingParams`) and the floor-model sources (``FLOORS``).

Part of :mod:`workbench.capture.keying` (paper section 3.1); see its docstring for the method.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from workbench.errors import DataError

__all__ = ["KeyingParams", "FLOORS"]


#: Sources of the floor colour model (``KeyingParams.floor``).
FLOORS = ("auto", "grass", "dominant")


@dataclass(frozen=True)
class KeyingParams:
    """Every number of the keying stage.

    Attributes
    ----------
    chroma_sigma : float
        Mahalanobis radius of the grass colour model in log-chromaticity (sigmas): a colour
        further from the grass mean is not grass.
    chroma_noise : float
        Noise per channel (grey levels) added to the model's covariance at each colour's
        own brightness (JPEG and sensor noise make dark chroma uncertain).
    min_brightness, max_brightness : float
        Brightness window of grass, as fractions of the median green level of the grass
        the model was fitted on: darker (black kit) or brighter is not grass. Shadows
        reach about 0.38 (sun 0.42 and contact 0.35 darkening together) on the dark stripe.
    diff_chroma : float
        Chromatic residual ``|c - a p|`` (grey levels, RGB norm) above which a pixel
        differs from its plate colour ``p`` (``a`` the brightness ratio).
    diff_shadow_ratio : float
        Brightness ratio ``a`` below which a pixel is darker than any shadow (foreground).
    diff_bright_ratio : float
        Brightness ratio above which a pixel is brighter than its plate (foreground).
    diff_luma : float
        Minimum brightness change (grey levels, RGB norm) for the two ratio tests, so
        noise on dark plate pixels (crowd, black boards) does not key.
    plate_grass_fraction : float
        A plate pixel is grass when at least this fraction of its samples were grass
        (a low value keeps a player standing still out of the plate's decision).
    plate_paint_fraction : float
        A pixel whose colour is paint (between grass and white) is background when at
        least this fraction of its plate samples were paint too: thin far lines alias and
        flicker between paint and grass from frame to frame.
    plate_matches : int
        Operator cameras: a pixel is background when it matches at least this many of
        its warped samples (or all, if fewer are valid): agrees with the sample by
        :func:`difference_key`, or lies within its 3 x 3 range plus ``range_tolerance``.
    range_tolerance : float
        Grey levels added to the 3 x 3 range of a sample.
    diff_open_px : int
        Radius of the opening that pixels keyed by the difference alone must survive
        (together with the chroma-keyed pixels around them): it removes the one-pixel
        slivers a plate leaves along line and board edges, and keeps a player's pixels
        over a line, which touch his pixels over grass.
    grass_area_px : float
        Diameter (pixels at 1920 wide, scaled with the image) of the closing that bridges
        the lines before the holes of the frame's grass are filled (:func:`grass_area`,
        the area the grass encloses). Inside it a plate pixel that is neither grass nor
        paint is a player who stood still while the plate was taken, and the chroma key
        decides there. 0: off.
    stood_reach : float
        A player standing still is in the plate; his white parts then look like line
        paint. Paint-coloured pixels within this geodesic distance (fraction of the image
        width; 8 px at 1920) of his other parts are taken back.
    marking_trust : float
        The projected markings (given calibration) are used only when at least this
        fraction of the paint-coloured pixels that the grass encloses lie on them
        (:func:`marking_agreement`: 0.85-0.95 with a good calibration, 0.05-0.45 with a
        wrong framing, which puts them tens of pixels off).
    off_marks : float
        With trusted markings, paint farther than this from them (fraction of the image
        width; 2 px at 1920, beyond the markings' own ``line_tolerance_px``) is not line
        paint: a white kit standing still while the plate was taken, or a white sleeve
        over a plate frame that showed the same slow player. 0.004 (8 px) until session
        15; on the demo's six operator cameras (frames 0-32 step 8, with ``dark_ratio``)
        0.901 -> 0.905, static cameras unchanged.
    chroma_area_px : float
        Without a plate, foreground is limited to the area the frame's grass encloses,
        closed by a disk of this diameter (pixels at 1920 wide): boards and stands are
        not grass and would key. The bodies of players standing in front of the far
        boards are inside; their heads above the boards are lost.
    plate_frames : int
        Frames sampled (evenly over the sequence) for a static camera's plate (9 or 27:
        a median of medians of 3 by OpenCV min / max, interleaved in time; otherwise the
        exact median).
    plate_window_s : float
        Operator cameras: the plate is made of the frames up to this long either side of
        the keyed frame, seconds.
    plate_stride_s : float
        Operator cameras: the plate frames ("hubs") are this far apart, seconds (at least
        one frame).
    plate_min_gap_s : float
        Operator cameras: plate frames closer than this to the keyed frame are not used
        (a player has not moved off his own pixels yet), seconds (at least one frame).
    register_scale : float
        Image scale for the ECC registration of operator frames.
    register_eps : float
        ECC stops when its correlation changes by less than this (1e-4: the homography
        then moves the image corners by at most ~0.03 px more than at 1e-6, with a third
        to a half fewer iterations).
    min_ecc : float
        Registrations whose ECC correlation is below this are discarded.
    plate_min_sharpness : float
        Operator cameras: a plate frame whose sharpness
        (:func:`~workbench.capture.keying.registration.frame_sharpness`) is below this
        fraction (at most 1) of the sharpest plate frame of the keyed frame is not used.
        A camera panning fast smears its frames: their
        lines and board edges blur into the grass's colour, so a line of the keyed frame
        finds no paint in them and keys as foreground (on the demo's cam10, frames 20-55
        are smeared 14 px and made lines key in frame 15). 0: every registered frame is
        used.
    region_height_m : float
        Height of the volume above the grass (pitch + run-off) whose image is the ground
        region: a person standing on the grass projects inside it.
    region_margin : float
        Extra margin of the ground region, as a fraction of the image width (calibration
        error, wrong framing).
    support_height_m : float
        A matte component must reach the image of the grass (pitch + run-off) below this
        height, metres, or lie within ``support_margin`` of one that does
        (:func:`~workbench.capture.keying.cleaning.keep_supported`): a person stands on the grass (0.6 m: a
        jump's feet included); patches of the crowd and board tops above the far boards,
        keyed by registration errors of a few pixels, do not. On the demo's six operator
        cameras (10 frames each) they were 8,100 of the 9,000 false pixels farther than
        8 px from any player; dropping them raised the IoU by 0.018 and lost no true pixel.
        0: every component stays.
    support_margin : float
        Growth of that image and the reach to a supported component, as a fraction of the
        image width (a calibration error of a few pixels). The reach is this in pixels (at
        least 1: 10 px at 1920); the growth is rounded up to whole steps of the ray grid of
        :func:`~workbench.capture.keying.geometry.ground_region` (8 px: 9.6 px grows 16 px
        at 1920, 4.8 px 8 px at 960).
    line_tolerance_px : float
        Half-width added to the projected markings (:func:`marking_mask`), pixels.
    line_chroma : float
        Distance in log-chromaticity from the grass-white mixing segment below which a
        colour is paint (:class:`PitchColourModel`).
    open_px : int or None
        Radius of the morphological opening (0: none). None: from the size of a player
        in the image (:func:`player_height_px`): 1 when a player is at least 60 px tall
        (an operator close-up: it removes the one-pixel streaks that aliasing of the far
        lines and board edges leaves), 0 for wide shots, whose players' limbs are one or
        two pixels wide.
    close_px : int
        Radius of the morphological closing (0: none).
    min_area_px : int or None
        Components smaller than this are removed; None: ``max(3, 5e-6 H W)`` (10 px at
        1920 x 1080).
    max_hole_px : int or None
        Holes up to this area are filled; None: the same as ``min_area_px``.
    keep_near_px : int
        Static cameras: a component of the difference key smaller than ``min_area_px`` stays
        when it lies within this many pixels of a component that is kept (a far player's
        boot or forearm the unmixing cut off him by a pixel; :func:`clean_matte`). Measured
        on the demo scene's static cameras (frames 0, 4, ..., 36, stewards left out): IoU
        0.771 (0) -> 0.782 (2), 0.781 (3), recall 0.856 -> 0.876; on the operator
        cameras' rules it cost 0.004, so they do not use it. 0: off. 2 (the default) takes
        the demo's keyed hull from 0.876 to 0.918 of the true body and Table 1's action+pose
        in-library hit rate from 87.1 % to 98.6 %, with the same tracks (README, Keying).
    floor : {"auto", "grass", "dominant"}
        Where the colour model comes from (:func:`fit_pitch_colour_model`): ``"grass"``
        the dominant green mode, ``"dominant"`` the dominant colour of the floor (an indoor
        floor of any colour), ``"auto"`` grass if there is enough of it, else the dominant
        colour.
    unmix_chroma : float
        Weight of the chroma channels (Cr, Cb) against luma in the unmixing of a static
        plate's difference key (:func:`plate_difference_key`): compressed footage keeps
        chroma at half resolution, so boundary pixels are decided mostly by luma.
    core_diff : float
        Weighted YCrCb distance from the plate (grey levels) above which a pixel that is
        not a shadow of the plate is foreground outright (the *core*).
    alpha_threshold : float
        A pixel next to the core is foreground when its unmixed foreground fraction
        (``F = alpha Fg + beta P``, Fg the colour of the nearest core pixel) exceeds this.
    min_diff : float
        ... and when it differs from the plate by at least this (grey levels).
    shadow_residual, shadow_chroma : float
        A pixel whose colour ``c`` is the plate's ``p`` scaled by ``a`` in
        ``shadow_min_ratio``..1.05 within a chromatic residual of
        ``sqrt(shadow_residual^2 + shadow_chroma^2 |p|^2 (1 - a)^2)`` (grey levels, RGB) is a
        shadow, never core (compressed footage averages chroma over 2 x 2 pixels, so at a
        shadow's edge the error grows with the light lost).
    shadow_min_ratio : float
        The darkest shadow, as a fraction of the plate's brightness. Measured on the demo
        scene's static cameras (10 frames each, pixels within 7 px of a player that differ
        from the plate): 23 background pixels darker than 0.5 against 974 between 0.5 and
        0.7, and 3180 player pixels between 0.3 and 0.5 (dark kit, hair and boots over
        grass look like a deep shadow). Sun shadows on real grass reach about 0.45 (the
        tests' shadows), so 0.4. On frames 2, 6, ..., 38 of the demo (not those tuned on),
        ``shadow_min_ratio`` / ``core_diff`` / ``min_diff`` / ``shadow_residual``:
        0.3 / 30 / 10 / 6 (before) IoU 0.750; 0.5 / 30 / 10 / 6 0.770; 0.5 / 25 / 12 / 8
        0.788; 0.4 / 25 / 12 / 8 0.779; 0.4 / 22 / 12 / 8 (now) 0.784.
    roi_diff : float
        Static plates: a block of the frame reduced by ``roi_scale`` whose colour differs
        from the reduced plate by more than this (grey levels, any channel) holds
        foreground candidates; only those blocks are keyed at full size.
    roi_scale : int
        Reduction of the candidate search, >= 1.
    operator_key : {"rules", "unmix"}
        Operator cameras: ``"rules"`` the per-pixel rules against every warped sample
        (:func:`key_frame`); ``"unmix"`` keys against the median of three other frames
        warped onto the frame and repaired (:func:`warped_background`), as a static camera.
        Measured on the demo scene (40 frames, operator cameras, stewards left out):
        ``"unmix"`` IoU 0.865 / 0.732 / 0.854 / 0.846 on cam06 / 08 / 09 / 10 against 0.831 /
        0.797 / 0.784 / 0.833, boundary median 0.12 px against 1.12, pooled 0.800 against
        0.813 (a lone frame next to a motion-blurred window keys badly: its warped frames are
        blurred), and about twice the time per frame; so ``"rules"`` stays the default.
    stood_area : float
        A static plate that shows a player who stood still (neither floor nor paint, inside
        the area the floor encloses) is repaired by inpainting from the floor around, for
        components up to this many squared player heights (bigger ones are painted
        markings or logos and stay).
    unsure_px : int
        Reach (8-connected steps, pixels) of the *unsure band* next to the matte
        (:func:`~workbench.capture.keying.difference.unsure_band`): pixels that differ from
        the background but were keyed background (thin dark limbs read as shadow, kit close
        to the floor's colour). The keying stage stores matte plus band
        (``mattes_keyed_wide``), the conservative matte the visual hull carves with
        ``ReconstructParams.unsure_band``; 0 (the default): no band, and no
        ``mattes_keyed_wide`` written. 8 takes the demo's
        keyed hull from 0.877 to 0.970 of the true body, but its fatter hulls lose the
        ball's track and 13 points of Table 1 (with ``ReconstructParams.strict_shapes``
        none of Table 1, the ball's track still lost; README, Keying), and it costs about 14 ms
        (static) and 35 ms (operator) more per 1920 x 1080 camera-frame.
    unsure_diff : float
        Weighted YCrCb distance from the background (grey levels) above which a pixel
        within ``unsure_px`` of the matte is in the unsure band.
    unsure_shadow_ratio : float
        ... unless it is a plain shadow of the background no darker than this fraction of
        its brightness (0: shadows are unsure too).
    refine_px : int
        Operator cameras (``operator_key="rules"``): pixels within this distance of the
        matte's boundary are decided again by unmixing against the warped plate
        (:func:`~workbench.capture.keying.frame.refine_boundary`); 0: off.
    mix_residual : float
        Operator boundary pixels: where the pure mix of the inner colour and the plate
        (:func:`~workbench.capture.keying.difference.mixing_alpha`) explains the pixel within
        this distance (weighted YCrCb, grey levels), its alpha is used when larger than the
        shadow-tolerant unmixing's: the edge of dark hair or a boot is such a mix, a shadow
        next to a bright kit is not (a red kit's shadowed grass at 0.6: residual 33). On the
        demo's six operator cameras (10 frames each) the IoU is 0.885 without the mix,
        0.891 with it at 12, 0.895 ungated. 0: off.
    dark_ratio : float
        Operator cameras: a pixel of the grass's colour class whose brightness ratio to its
        warped plate's grass (``a = f.p / p.p``, RGB; :func:`~workbench.capture.keying.frame.darker_than_shadow`)
        is below this is no shadow and is foreground (if it survives the opening of
        ``diff_open_px``). Black boots, dark hair and shorts come out of 4:2:0 compression
        with a tint of the grass's chroma, and the colour model, whose chroma test widens
        at low brightness so that shadowed grass stays grass, calls them grass. The
        synthetic sun shadow keeps 0.58 of the light, a real one on grass about 0.3-0.6
        under an open sky. On the demo's six operator cameras (frames 0-32 step 8) the
        IoU goes 0.878 -> 0.895 with it alone; with the grass samples of
        :func:`~workbench.capture.keying.frame.refine_boundary` and ``off_marks`` 2 px,
        0.899 at 0.33, 0.905 at 0.45, 0.908 at 0.55 (README, Keying). Where the inner colour
        of a refined boundary pixel is this dark, the pure mix's alpha decides. A moving
        shadow darker than this keys: in the panned test scene of ``tests/test_matting.py`` a
        player's shadow that keeps 0.5 of the light stays background (1 of its 360 pixels
        keyed), at 0.45 35 pixels key, at 0.40 and below all of them. 0: off.
    restore_chroma : {"auto", "on", "off"}
        ``"on"``: decide boundary pixels on chroma re-estimated at full resolution from the
        luma (:func:`~workbench.capture.keying.chroma.restore_chroma`). 4:2:0 footage
        (Motion-JPEG, broadcast) holds one chroma sample per 2 x 2 pixels, so a far player's
        limb one or two pixels wide has the grass's chroma mixed into his. Applied to what
        the static key unmixes (the changed blocks) and to an operator camera's refined band
        (:func:`~workbench.capture.keying.frame.refine_boundary`). ``"off"``: the decoded
        chroma. ``"auto"`` (the default): :func:`~workbench.capture.keying.session.iter_keyed`
        turns it on for a camera whose footage is a video in a lossy codec (not FFV1) and
        off for lossless footage (FFV1, a ``frames`` array), which it would blur; a frame
        keyed alone (:func:`~workbench.capture.keying.frame.key_frame`) with ``"auto"`` is
        not restored. Measured on the demo scene (README, Keying).
    restore_chroma_eps : float
        The ridge of that fit, squared grey levels: in a 3 x 3 window whose luma varies by
        less than about its square root the chroma stays about the decoded chroma's mean.
        On the demo's static cameras 4 / 16 / 64 gave IoU 0.805 / 0.804 / 0.802.
    """

    chroma_sigma: float = 5.0
    chroma_noise: float = 3.0
    min_brightness: float = 0.25
    max_brightness: float = 1.6
    diff_chroma: float = 22.0
    diff_shadow_ratio: float = 0.33
    diff_bright_ratio: float = 1.15
    diff_luma: float = 25.0
    plate_grass_fraction: float = 0.3
    plate_paint_fraction: float = 0.4
    plate_matches: int = 2
    range_tolerance: float = 8.0
    diff_open_px: int = 1
    grass_area_px: float = 12.0
    stood_reach: float = 0.004
    marking_trust: float = 0.75
    off_marks: float = 0.001
    chroma_area_px: float = 60.0
    plate_frames: int = 9
    plate_window_s: float = 1.0
    plate_stride_s: float = 0.2
    plate_min_gap_s: float = 0.12
    register_scale: float = 0.25
    register_eps: float = 1e-4
    min_ecc: float = 0.8
    plate_min_sharpness: float = 0.5
    region_height_m: float = 2.5
    region_margin: float = 0.02
    support_height_m: float = 0.6
    support_margin: float = 0.005
    line_tolerance_px: float = 3.0
    line_chroma: float = 0.15
    open_px: int | None = None
    close_px: int = 0
    min_area_px: int | None = None
    max_hole_px: int | None = None
    keep_near_px: int = 2
    floor: str = "auto"
    unmix_chroma: float = 0.3
    core_diff: float = 22.0
    alpha_threshold: float = 0.45
    min_diff: float = 12.0
    shadow_residual: float = 8.0
    shadow_min_ratio: float = 0.4
    shadow_chroma: float = 0.15
    roi_diff: float = 4.0
    roi_scale: int = 4
    stood_area: float = 0.5
    operator_key: str = "rules"
    refine_px: int = 1
    mix_residual: float = 12.0
    dark_ratio: float = 0.45
    unsure_px: int = 0
    unsure_diff: float = 8.0
    unsure_shadow_ratio: float = 0.0
    restore_chroma: str = "auto"
    restore_chroma_eps: float = 16.0

    def __post_init__(self):
        if self.floor not in FLOORS:
            raise DataError("KeyingParams", f"floor must be one of {', '.join(FLOORS)}, got {self.floor!r}")
        for name in ("chroma_sigma", "core_diff", "min_diff", "shadow_residual", "shadow_chroma", "roi_diff",
                     "shadow_min_ratio", "unsure_shadow_ratio", "restore_chroma_eps", "plate_min_sharpness",
                     "support_height_m", "support_margin", "mix_residual", "dark_ratio"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise DataError("KeyingParams", f"{name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.unmix_chroma, (int, float)) and 0 <= self.unmix_chroma <= 4):
            raise DataError("KeyingParams", f"unmix_chroma must be in [0, 4], got {self.unmix_chroma!r}")
        if self.plate_min_sharpness > 1:
            raise DataError("KeyingParams", f"plate_min_sharpness must be in [0, 1] (a fraction of the sharpest "
                                            f"plate frame), got {self.plate_min_sharpness!r}")
        if self.dark_ratio >= 1:
            raise DataError("KeyingParams", f"dark_ratio must be in [0, 1) (a brightness ratio below any "
                                            f"shadow's), got {self.dark_ratio!r}")
        if not (isinstance(self.alpha_threshold, (int, float)) and 0 < self.alpha_threshold < 1):
            raise DataError("KeyingParams", f"alpha_threshold must be in (0, 1), got {self.alpha_threshold!r}")
        if not (isinstance(self.roi_scale, (int, np.integer)) and 1 <= self.roi_scale <= 16):
            raise DataError("KeyingParams", f"roi_scale must be an integer in 1..16, got {self.roi_scale!r}")
        if not (isinstance(self.plate_frames, (int, np.integer)) and self.plate_frames >= 1):
            raise DataError("KeyingParams", f"plate_frames must be an integer >= 1, got {self.plate_frames!r}")
        if self.operator_key not in ("unmix", "rules"):
            raise DataError("KeyingParams", f"operator_key must be 'unmix' or 'rules', got {self.operator_key!r}")
        if not (isinstance(self.refine_px, (int, np.integer)) and 0 <= self.refine_px <= 8):
            raise DataError("KeyingParams", f"refine_px must be an integer in 0..8, got {self.refine_px!r}")
        if not (isinstance(self.unsure_px, (int, np.integer)) and 0 <= self.unsure_px <= 64):
            raise DataError("KeyingParams", f"unsure_px must be an integer in 0..64, got {self.unsure_px!r}")
        if not (isinstance(self.unsure_diff, (int, float)) and np.isfinite(self.unsure_diff) and self.unsure_diff >= 0):
            raise DataError("KeyingParams", f"unsure_diff must be a finite number >= 0, got {self.unsure_diff!r}")
        if not (isinstance(self.keep_near_px, (int, np.integer)) and 0 <= self.keep_near_px <= 16):
            raise DataError("KeyingParams", f"keep_near_px must be an integer in 0..16, got {self.keep_near_px!r}")
        if self.restore_chroma not in ("auto", "on", "off"):
            raise DataError("KeyingParams", f"restore_chroma must be 'auto', 'on' or 'off', got {self.restore_chroma!r}")
        if not (isinstance(self.stood_area, (int, float)) and self.stood_area >= 0):
            raise DataError("KeyingParams", f"stood_area must be >= 0, got {self.stood_area!r}")

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    def opening_for(self, player_px: float | None) -> int:
        """``open_px``, or the automatic radius for players ``player_px`` tall."""
        if self.open_px is not None:
            return int(self.open_px)
        if player_px is None or not np.isfinite(player_px):
            return 0
        return int(min(2, player_px // 60))

    def support_reach_px(self, width: int) -> int:
        """``support_margin`` in pixels for an image ``width`` wide (at least 1)."""
        return max(1, int(round(self.support_margin * width)))

    def area_floor(self, shape) -> int:
        """``min_area_px`` for an image of shape (H, W, ...)."""
        if self.min_area_px is not None:
            return int(self.min_area_px)
        return max(3, int(round(5e-6 * shape[0] * shape[1])))

    def hole_ceiling(self, shape) -> int:
        """``max_hole_px`` for an image of shape (H, W, ...)."""
        return int(self.max_hole_px) if self.max_hole_px is not None else self.area_floor(shape)
