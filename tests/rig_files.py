"""Rig calibration files written by hand, the way the tools that make them lay them out, for
the tests of the readers (:mod:`workbench.session.rig_calibration`) and of ``import``."""

import cv2
import numpy as np


def pose2sim_toml(cams, keys, names=None, size_float=True):
    """A TOML as Pose2Sim's toml_write and aniposelib's CameraGroup.dump lay it out, written here
    by hand (4 distortion terms, floats for the size, a [metadata] table)."""
    out = []
    for cam, key, name in zip(cams, keys, names or keys):
        K, d, t = (np.asarray(a, float).tolist() for a in (cam.K[0], cam.dist[0], cam.t[0]))
        K = np.array(K, dtype=object)
        r = cv2.Rodrigues(cam.R[0])[0].ravel().tolist()
        w, h = (f"{s:.1f}" for s in cam.size) if size_float else (str(s) for s in cam.size)
        out += [f"[{key}]", f'name = "{name}"', f"size = [ {w}, {h}]",
                f"matrix = [ [ {K[0, 0]!r}, 0.0, {K[0, 2]!r}], [ 0.0, {K[1, 1]!r}, {K[1, 2]!r}], [ 0.0, 0.0, 1.0]]",
                f"distortions = [ {d[0]!r}, {d[1]!r}, {d[2]!r}, {d[3]!r}]",
                f"rotation = [ {r[0]!r}, {r[1]!r}, {r[2]!r}]", f"translation = [ {t[0]!r}, {t[1]!r}, {t[2]!r}]",
                "fisheye = false", ""]
    return "\n".join(out + ["[metadata]", "adjusted = false", "error = 0.0", ""])


def qca_text(cams, left=0, top=0, mm=1000.0):
    """A Qualisys .qca.txt of the cameras, written from the format's definition: intrinsics and
    distortion in 1/64 pixel on the sensor (the video window at left, top), the camera's
    position in mm and its orientation with y and z turned over."""
    rows = ['<?xml version="1.0" encoding="ASCII"?>', '<calibration type="regular">', "  <cameras>"]
    for cam in cams:
        K, d, R, t = cam.K[0], cam.dist[0].tolist(), cam.R[0], cam.t[0]
        M = (np.diag([1.0, -1.0, -1.0]) @ R).tolist()
        C = (-R.T @ t * mm).tolist()
        K = np.array(K.tolist(), dtype=object)
        w, h = cam.size
        r = " ".join(f'r{i + 1}{j + 1}="{M[i][j]!r}"' for i in range(3) for j in range(3))
        rows += [f'    <camera active="1" serial="{cam.name}" model="none">',
                 f'      <fov_video left="{left}" top="{top}" right="{left + w - 1}" bottom="{top + h - 1}"/>',
                 f'      <transform x="{C[0]!r}" y="{C[1]!r}" z="{C[2]!r}" {r}/>',
                 f'      <intrinsic focalLengthU="{K[0, 0] * 64!r}" focalLengthV="{K[1, 1] * 64!r}" '
                 f'centerPointU="{(K[0, 2] + left) * 64!r}" centerPointV="{(K[1, 2] + top) * 64!r}" '
                 f'radialDistortion1="{d[0] * 64!r}" radialDistortion2="{d[1] * 64!r}" radialDistortion3="0.0" '
                 f'tangentalDistortion1="{d[2] * 64!r}" tangentalDistortion2="{d[3] * 64!r}"/>',
                 "    </camera>"]
    return "\n".join(rows + ["  </cameras>", "</calibration>", ""])


def easymocap_pair(folder, cams, names=None, sizes=True, rodrigues=False):
    """EasyMocap's intri.yml and extri.yml of the cameras, as its ``write_intri`` / ``write_extri``
    lay them out (``names``; ``K_``, ``dist_`` and optionally ``H_``, ``W_``; ``Rot_`` or ``R_``, ``T_``)."""
    names = names or [c.name for c in cams]
    fi = cv2.FileStorage(str(folder / "intri.yml"), cv2.FILE_STORAGE_WRITE)
    fe = cv2.FileStorage(str(folder / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    for fs in (fi, fe):
        fs.write("names", names)
    for cam, n in zip(cams, names):
        fi.write(f"K_{n}", np.asarray(cam.K[0], float))
        fi.write(f"dist_{n}", np.asarray(cam.dist[0], float).reshape(1, 5))
        if sizes:
            fi.write(f"W_{n}", int(cam.size[0]))
            fi.write(f"H_{n}", int(cam.size[1]))
        fe.write(f"R_{n}", cv2.Rodrigues(np.asarray(cam.R[0], float))[0])
        if not rodrigues:
            fe.write(f"Rot_{n}", np.asarray(cam.R[0], float))
        fe.write(f"T_{n}", np.asarray(cam.t[0], float).reshape(3, 1))
    fi.release()
    fe.release()
    return folder / "intri.yml", folder / "extri.yml"
