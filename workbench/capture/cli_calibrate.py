"""The ``workbench calibrate`` command (registered by :mod:`workbench.cli`).

::

    workbench calibrate --image FILE --init FILE [--pitch LxW] [--json] [--out PNG]
    workbench calibrate SESSION [--init FILE] [--pitch LxW] [--json]

With ``--image``: one broadcast image is calibrated from the correspondences of
``--init`` (``{"points": [{"image": [u, v], "pitch": [x, y]}, ...]}``, at least four, no
three of four on a line), then refined on its line pixels
(:func:`workbench.capture.calibrate.refine_camera`). ``--json`` prints
``{"homography": 3x3 (pitch x, y, 1 metres -> pixels, before lens distortion), "camera": {"K", "R", "t", "dist"},
"line_residual_px", "initial_line_residual_px"}``; ``--out`` writes the overlay PNG
(line pixels blue, the initial model yellow, the fitted one red).

With a SESSION: every camera with footage is calibrated over the sequence
(:mod:`workbench.capture.calibrate_track`) and the estimate becomes the calibration the
pipeline uses (the one it replaces is kept as the ``calibration_given`` product, the true
one stays the true one). ``--init`` then holds ``{"cameras": {NAME: {"frame": F, "points":
[...]}}}``; a camera it does not name starts from the session's calibration at frame 0.
``--json`` prints ``{"cameras": {NAME: {"median_px", "p95_px", "reinitialisations",
...}}}``, the reprojection error of the pitch model's points against the true camera over
all frames (when the session has one), beside the given calibration's (``given_median_px``,
``given_p95_px``) and over the first and last tenth of the frames (``first_tenth_median_px``,
``last_tenth_median_px``: drift).

Bad input (a missing or garbled file, too few or collinear points, an image that is not
one) prints one line naming the file and field and exits with status 2.
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["add_calibrate_command"]


def _camera_json(cam) -> dict:
    return {"K": cam.K.tolist(), "R": cam.R.tolist(), "t": cam.t.tolist(), "dist": list(map(float, cam.dist)),
            "size": list(cam.size)}


def _read_image(path: Path):
    import cv2

    from workbench.errors import DataError

    if not path.is_file():
        raise DataError(path, "image file does not exist")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DataError(path, "cannot be read as an image (PNG, JPEG, ...)")
    return bgr[..., ::-1].copy()


def _cmd_image(args) -> int:
    import cv2

    from workbench.capture import calibrate as cb
    from workbench.errors import DataError

    if args.init is None:
        raise DataError("--init", "calibrating one image needs --init FILE with at least 4 image-to-pitch points")
    rgb = _read_image(Path(args.image))
    h, w = rgb.shape[:2]
    length, width = cb.parse_pitch_size(args.pitch)
    model = cb.pitch_model(length, width)
    uv, xy = cb.read_correspondences(args.init)
    outside = (uv[:, 0] < -0.5) | (uv[:, 0] > w - 0.5) | (uv[:, 1] < -0.5) | (uv[:, 1] > h - 0.5)
    if outside.any():
        i = int(outside.argmax())
        raise DataError(args.init, f"field 'points[{i}].image' {uv[i].tolist()} is outside the {w}x{h} image")
    cam0, _ = cb.initial_camera(uv, xy, (w, h), where=args.init)
    lines = cb.line_pixels(rgb)
    ref = cb.refine_camera(cam0, lines, model)
    cam = ref.camera
    H = cb.camera_homography(cam)
    if args.out:
        out = Path(args.out)
        if not cv2.imwrite(str(out), cb.draw_overlay(rgb, cam, model, lines, cam0)[..., ::-1]):
            raise DataError(out, "cannot write the overlay PNG")
    doc = {"image": str(args.image), "size": [w, h], "homography": H.tolist(), "camera": _camera_json(cam),
           "line_residual_px": ref.residual_px, "initial_line_residual_px": ref.initial_residual_px,
           "lines_found": round(ref.found, 4), "model_points_in_view": ref.visible, "refined": ref.ok,
           "note": ref.reason}
    if args.json:
        print(json.dumps(doc))
    else:
        f = cam.K[0, 0]
        c = cam.centre
        print(f"{args.image}: {w}x{h}, focal {f:.1f} px, camera at ({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}) m, "
              f"k1 {cam.dist[0]:+.4f}")
        ir = "n/a" if ref.initial_residual_px is None else f"{ref.initial_residual_px:.2f}"
        fr = "n/a" if ref.residual_px is None else f"{ref.residual_px:.2f}"
        print(f"  line residual {ir} px from the points -> {fr} px refined "
              f"({ref.found:.0%} of {ref.visible} model points on a line)" + (f"; {ref.reason}" if ref.reason else ""))
        if args.out:
            print(f"  overlay: {args.out}")
    return 0


def _cmd_calibrate(args) -> int:
    from workbench.errors import DataError
    from workbench.pipeline import record_calibrate

    if args.image is not None:
        if args.session is not None:
            raise DataError(args.session, "give a SESSION or --image FILE, not both")
        return _cmd_image(args)
    if args.session is None:
        raise DataError("calibrate", "give a SESSION folder, or --image FILE --init FILE")
    from workbench.capture.calibrate_track import run_session_calibration

    return run_session_calibration(args, record=record_calibrate)


def add_calibrate_command(sub) -> None:
    """Register ``workbench calibrate`` on the command line's sub-parsers."""
    ca = sub.add_parser("calibrate", help="calibrate cameras from the pitch markings (a session, or one image)",
                        description="Calibrate from the pitch markings against the pitch model: one broadcast image "
                                    "(--image with --init points), or every camera of a SESSION over its frames "
                                    "(static cameras once, operator cameras tracked frame to frame); the session's "
                                    "estimate becomes the calibration the pipeline uses.")
    ca.add_argument("session", nargs="?", help="session folder (omit with --image)")
    ca.add_argument("--image", help="one broadcast image (PNG or JPEG) to calibrate")
    ca.add_argument("--init", help='correspondences JSON: {"points": [{"image": [u, v], "pitch": [x, y]}, ...]} '
                                   'for --image; {"cameras": {NAME: {"frame": F, "points": [...]}}} for a session')
    ca.add_argument("--pitch", default="105x68", help="pitch LENGTHxWIDTH in metres (default 105x68)")
    ca.add_argument("--out", help="with --image: write the overlay of the fitted model as this PNG")
    ca.add_argument("--json", action="store_true", help="print the result as one JSON object")
    ca.add_argument("--cameras", help="session mode: only these cameras, comma-separated names (default all)")
    ca.add_argument("--no-progress", action="store_true", help="no progress bar (session mode)")
    ca.set_defaults(func=_cmd_calibrate)
