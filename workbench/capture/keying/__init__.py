"""Mattes from RGB frames: chroma key + difference keying (paper section 3.1, Grau et al.).

The paper segments each broadcast frame "using a hybrid chroma-key and difference keying
technique". This package is that stage, on plain arrays, with OpenCV throughout:

1. **Pitch colour** (:class:`PitchColourModel`, :func:`fit_pitch_colour_model`). Grass is a
   Gaussian in *log-chromaticity* ``(log(R/G), log(B/G))``. Mowing stripes, sun shadows and
   contact shadows scale all three channels together, so they move a grass pixel in
   brightness only and leave its log-chromaticity where it was: stripes and shadows stay
   grass. The Gaussian is fitted to the dominant green mode of a frame (greenish pixels,
   then a few rounds of 3.5-sigma trimming, so white lines, players and boards drop out);
   each colour is tested with the model's covariance plus the noise covariance at its own
   brightness (dark chroma is noisy), inside a brightness window (shadows down to
   ``min_brightness``). Colours between grass and white are *paint* (line paint and its
   antialiased edges). Classifying is one lookup in a table of all 2^24 RGB colours.
2. **Chroma key** (:func:`chroma_key`): foreground = not grass, inside the ground region
   (:func:`ground_region`: the image of the grass rectangle and 2.5 m above it, from the
   given calibration, with a margin; an imported recording's capture volume instead of the
   pitch's rectangle when the session has one).
3. **Background plate**. A static camera: a given plate (``plate_<camera>``, e.g. from
   ``workbench import``) or the per-channel median of frames spread over the sequence
   (:func:`temporal_median`), the players who stood still while it was taken painted over
   from the floor around (:func:`repair_plate`; :func:`background_plate`). An operator
   (pan / tilt / zoom) camera turns about a fixed centre, so its other frames map onto the
   current one by homographies; these are measured from the images
   (:func:`register_homography`, ECC on quarter-size grey frames: the given calibration,
   with its errors and wrong-framing windows, does not enter), and the plate is the frames
   a second either side, warped (:class:`WarpedPlate`), less those a fast pan smeared
   (:func:`~workbench.capture.keying.registration.frame_sharpness`: their lines blur into
   the grass's colour, and a line of the keyed frame would find no paint in them).
4. **Difference key** (:func:`difference_key`): a shadow-tolerant colour difference against
   the plate (brightness ratio and chromatic residual, after Horprasert et al.), plus a
   match test against the plate's 3 x 3 local range, so neither a shadow over a line nor a
   sub-pixel registration error at an edge keys.
5. **Combination** (:func:`key_frame`). A static camera's plate is exact but for the
   footage's compression, so the difference decides alone (:func:`plate_difference_key`):
   only blocks that changed are looked at, a pixel far from the plate colour that is not
   its shadow is foreground, and a boundary pixel is unmixed between its nearest
   foreground colour and the plate (:func:`unmix_key`), which puts the boundary where half
   the pixel is covered. The colour model then serves the plate repair, and any floor
   colour works (``KeyingParams.floor``). Operator cameras, per pixel of the ground region that is not grass
   (grass, lit, striped or shadowed, is background)::

       foreground = (plate is grass and [static: differs from the plate])
                    or (plate is not grass and differs from the plate)

   then: paint over a plate showing paint is line (background); a plate that is neither
   grass nor paint, inside the area the grass encloses (:func:`grass_area`), is a player
   who stood still while the plate was taken, and the colour decides there (his white
   parts are taken back within a short reach); pixels keyed by the difference alone must
   survive a small opening of the whole foreground (the slivers a plate leaves along line
   and board edges do not). The projected pitch markings (:func:`marking_mask`) help
   where they fit the frame (:func:`marking_agreement`). Without a plate (``plate="none"``)
   foreground is the non-grass the grass encloses, minus paint on fitting markings.
   On 4:2:0 footage (one chroma sample per 2 x 2 pixels) the pixels that are unmixed (a
   static camera's changed blocks, an operator camera's boundary, :func:`refine_boundary`)
   have their chroma re-estimated from the full-resolution luma first
   (:func:`~workbench.capture.keying.chroma.restore_chroma`, ``KeyingParams.restore_chroma``).
   An operator camera's boundary pixel takes the larger of two unmixings' alphas, the
   shadow-tolerant one and, where it explains the pixel, the pure mix
   (:func:`~workbench.capture.keying.difference.mixing_alpha`): the edge of dark hair or a
   boot would read as shadowed grass by the first alone.
6. **Clean-up** (:func:`clean_matte`): an opening scaled to the players' size in the image
   (none for wide shots), removal of components below an area, filling of small holes;
   then the components that stand on nothing go
   (:func:`~workbench.capture.keying.cleaning.keep_supported`): a person's image reaches
   the image of the grass below ``KeyingParams.support_height_m``, a patch of the crowd
   over the far boards does not.

:func:`key_frame` keys one frame; :func:`key_session` keys a session (plates per static
camera, registration per operator camera) and can store the result as a session array;
:func:`evaluate_keying` measures any matte stack against the synthetic truth: IoU,
boundary error (pixels), precision and recall per camera, with and without the pitch-side
stewards (real people in the footage, absent from the truth).

Images are RGB uint8, shape (H, W, 3); mattes are bool (H, W), True = foreground.

Modules, lowest first (a module imports only those above it):

- :mod:`~workbench.capture.keying.params`: :class:`KeyingParams`, ``FLOORS``;
- :mod:`~workbench.capture.keying.checks`: input checks of frames and masks;
- :mod:`~workbench.capture.keying.colour`: the pitch colour model and the chroma key;
- :mod:`~workbench.capture.keying.cleaning`: grass area, clean-up of mattes, support;
- :mod:`~workbench.capture.keying.geometry`: ground region, pitch markings, player height;
- :mod:`~workbench.capture.keying.plates`: static cameras' background plates;
- :mod:`~workbench.capture.keying.difference`: difference and unmixing keys;
- :mod:`~workbench.capture.keying.registration`: operator cameras' registration and warped plates;
- :mod:`~workbench.capture.keying.frame`: :func:`key_frame`;
- :mod:`~workbench.capture.keying.session`: :func:`iter_keyed`, :func:`key_session`;
- :mod:`~workbench.capture.keying.evaluation`: :func:`evaluate_keying` and its measures.

This ``__init__`` exports what callers of the stage use; the building blocks are imported
from their modules.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> frame = np.empty((120, 160, 3), np.uint8)
>>> frame[:] = (70, 130, 55)
>>> frame[:, ::20] = (60, 110, 45)                      # darker mowing stripes
>>> frame[40:80, 70:80] = (200, 30, 40)                 # a red player
>>> frame[85:95, 60:90] = (42, 78, 33)                  # its shadow
>>> model = fit_pitch_colour_model(frame)
>>> fg = chroma_key(frame, model)
>>> int(fg.sum()), bool(fg[90, 75])
(400, False)
"""

from workbench.capture.keying.colour import PitchColourModel, chroma_key, fit_pitch_colour_model
from workbench.capture.keying.evaluation import (
                                                 boundary_error_px,
                                                 evaluate_keying,
                                                 matte_iou,
                                                 steward_mask,
                                                 unusable_frames,
)
from workbench.capture.keying.frame import key_frame
from workbench.capture.keying.params import FLOORS, KeyingParams
from workbench.capture.keying.session import iter_keyed, key_session

__all__ = [
    "KeyingParams",
    "FLOORS",
    "PitchColourModel",
    "fit_pitch_colour_model",
    "chroma_key",
    "key_frame",
    "iter_keyed",
    "key_session",
    "evaluate_keying",
    "matte_iou",
    "boundary_error_px",
    "steward_mask",
    "unusable_frames",
]
