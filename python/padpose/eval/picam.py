"""The H helipad on real Raspberry Pi frames (``../shared/data/helipad-picam``): its template pad made from one
frame by ``padpose pad-from-photo``, every frame through the one pipeline (no detector was trained on this pad:
the whole frame is searched, then the tracker holds the pad), and vision's pad-plane roll and pitch against the
IMU's after fitting one mount rotation and one clock offset (``padpose.eval.attitude``)."""
from __future__ import annotations

import glob
import os
from dataclasses import dataclass

import numpy as np

from .. import _core
from .attitude import AttitudeFit, capture_time, fit_mount_and_clock, read_imu

# The template: frame 26 (among the sharpest), the printed sheet's corners read off it by eye (px, TL TR BR BL of
# the sheet as it lies in that frame), an A4 sheet landscape. Its size does not change roll and pitch.
TEMPLATE_FRAME = 26
TEMPLATE_CORNERS = [[289.0, 203.0], [563.0, 152.0], [557.0, 298.0], [318.0, 337.0]]
SHEET_M = (0.297, 0.210)
# Frames with the whole sheet in view, judged by eye on contact sheets of all 180 frames (frames 36-89 have it cut
# by the image's edge in many frames and were not judged one by one; 0-8 have it cut).
IN_VIEW = [(9, 35), (90, 179)]


@dataclass
class PicamResult:
    frames: int                 # frames in the folder
    found: int                  # frames the pad was found in
    in_view: int                # frames judged to have the pad fully in view (IN_VIEW)
    found_in_view: int          # of those, found
    fit: AttitudeFit
    ms_median: float            # the pipeline's time a frame, ms (median)
    names: list
    found_flags: list
    tilt_in_view_deg: np.ndarray = None  # the fit's tilt angles on the found frames judged fully in view (IN_VIEW)

    def summary(self) -> str:
        f = self.fit
        return (f"frames {self.frames}, found {self.found}; pad fully in view {self.in_view}, found "
                f"{self.found_in_view} ({100 * self.found_in_view / max(self.in_view, 1):.1f} %); clock offset "
                f"{f.clock_offset_s * 1e3:+.0f} ms (IMU minus frame), mount {f.mount_deg:.1f} deg from the body axes; "
                f"vision vs IMU on {f.used} frames: tilt angle median {np.median(f.angle_deg):.2f} deg, "
                f"|roll| median {np.median(np.abs(f.d_roll_deg)):.2f} deg, |pitch| median "
                f"{np.median(np.abs(f.d_pitch_deg)):.2f} deg, p90 {np.percentile(f.angle_deg, 90):.2f} deg; on the "
                f"{len(self.tilt_in_view_deg)} found in full view: tilt median {np.median(self.tilt_in_view_deg):.2f} "
                f"deg, p90 {np.percentile(self.tilt_in_view_deg, 90):.2f} deg; {self.ms_median:.1f} ms a frame (median)")


def _pad_from_photo(data_dir, out, corners, camera=None) -> str:
    import contextlib
    import io

    from ..cli import main

    folder = os.path.join(str(data_dir), "helipad-picam")
    frames = sorted(glob.glob(os.path.join(folder, "*.jpg")))
    c = ",".join(f"{v:.3f}" for p in corners for v in p)
    with contextlib.redirect_stdout(io.StringIO()):
        rc = main(["pad-from-photo", frames[TEMPLATE_FRAME], "--corners", c, "--width-m", str(SHEET_M[0]),
                   "--height-m", str(SHEET_M[1]), "--out", out, "--px", "400", "--camera",
                   camera or os.path.join(folder, "camera.yaml")])
    if rc != 0:
        raise RuntimeError(f"pad-from-photo failed ({rc})")
    return out


def _square_h(q):
    """Homography (3 x 3) taking the template's (Xn, Yn) square corners to the quad q (4 x 2: TL TR BR BL)."""
    sq = np.array([[-1, 1], [1, 1], [1, -1], [-1, -1]], float)
    A = []
    b = []
    for (X, Y), (u, v) in zip(sq, q):
        A.append([X, Y, 1, 0, 0, 0, -u * X, -u * Y])
        A.append([0, 0, 0, X, Y, 1, -v * X, -v * Y])
        b += [u, v]
    h = np.linalg.solve(np.array(A), np.array(b))
    return np.append(h, 1.0).reshape(3, 3)


def _rigidity(H):
    """How far a plane-to-normalised-image homography (of metric plane coordinates) is from a rigid pose's:
    its first two columns' cosine and their lengths' relative difference."""
    h1, h2 = H[:, 0], H[:, 1]
    n1, n2 = np.linalg.norm(h1), np.linalg.norm(h2)
    return np.array([h1 @ h2 / (n1 * n2), (n1 - n2) / (n1 + n2)])


def _correction(c):
    """The template's correction, (Xn, Yn) of the new template -> of the old: aspect, skew and the two projective
    terms (a similarity of the plane, which no frame can see, is left out: the template stays where it was read)."""
    a, k, p, q = c
    return np.array([[1.0 + a, k, 0.0], [0.0, 1.0, 0.0], [p, q, 1.0]])


def focal_scaled(cam, s):
    """The camera with its focal length scaled by s after the lens: undistorted normalised coordinates divided by s,
    the same pixels (k1 k2 k3 scaled by s^2, s^4, s^6 and p1 p2 by s, so that every pixel keeps its ray's
    distortion)."""
    out = _core.Camera(cam.fx * s, cam.fy * s, cam.cx, cam.cy, list(cam.dist), cam.width, cam.height)
    k1, k2, p1, p2, k3 = (list(cam.dist) + [0.0] * 5)[:5]
    out.dist = [k1 * s ** 2, k2 * s ** 4, p1 * s, p2 * s, k3 * s ** 6]
    out.response = cam.response
    return out


def refine_corners(cam, homographies, corners_px, size_m=SHEET_M, iterations=15, fit_focal=True):
    """The template frame's four corners corrected so that every frame's homography is a rigid plane's: Gauss-
    Newton on the columns' orthogonality and equal length over the template's aspect, skew and projective terms
    (``_correction``) and (``fit_focal``) the camera's focal-length scale (``focal_scaled``), as a plane-target
    calibration does. ``homographies``: H_norm_pad of each frame, aligned with the template made from
    ``corners_px``. Returns the corners (px), the RMS rigidity before and after, the correction and the focal scale."""
    q0 = np.array([cam.undistort(list(p)) for p in corners_px], float)
    Hq0 = _square_h(q0)
    S = np.diag([size_m[0] / 2, size_m[1] / 2, 1.0])
    Sinv = np.linalg.inv(S)
    Hs = [np.asarray(H, float) @ S for H in homographies]  # (Xn, Yn) of the first template -> normalised image
    npar = 5 if fit_focal else 4

    def per_frame(c):
        C = _correction(c[:4])
        A = np.diag([np.exp(-c[4]), np.exp(-c[4]), 1.0]) if fit_focal else np.eye(3)
        return np.array([_rigidity(A @ H @ C @ Sinv) for H in Hs])  # N x 2

    # Huber weights a frame (iteratively reweighted, k = 1.5 x the median frame's misfit): a frame whose alignment
    # went wrong or that the rolling shutter sheared far (one frame 0.3 where the median is 0.02) does not pull the
    # correction and the focal length.
    w = np.ones(len(Hs))

    def resid(c):
        return (per_frame(c) * w[:, None]).ravel()

    c = np.zeros(npar)
    before = float(np.sqrt(np.mean(per_frame(c) ** 2)))
    for _ in range(5):
        r = resid(c)
        for _ in range(iterations):
            J = np.empty((len(r), npar))
            for k in range(npar):
                e = np.zeros(npar)
                e[k] = 1e-6
                J[:, k] = (resid(c + e) - resid(c - e)) / 2e-6
            c2 = c + np.linalg.lstsq(J, -r, rcond=None)[0]
            r2 = resid(c2)
            if r2 @ r2 >= r @ r:
                break
            c, r = c2, r2
        e = np.linalg.norm(per_frame(c), axis=1)
        k_huber = 1.5 * float(np.median(e))
        w = np.sqrt(np.where(e <= k_huber, 1.0, k_huber / np.maximum(e, 1e-12)))
    r = per_frame(c)
    after = float(np.sqrt(np.mean(r ** 2)))
    sq = np.array([[-1, 1, 1], [1, 1, 1], [1, -1, 1], [-1, -1, 1]], float).T
    x = Hq0 @ _correction(c[:4]) @ sq
    q = (x[:2] / x[2]).T
    # The corners' pixels are the same through the focal-scaled camera (its distortion keeps every pixel's ray).
    return [list(cam.distort(list(p))) for p in q], before, after, c[:4], float(np.exp(c[4])) if fit_focal else 1.0


def _distort(x, d):
    """OpenCV's lens model (k1 k2 p1 p2 k3) on normalised undistorted points x (... x 2)."""
    k1, k2, p1, p2, k3 = d
    X, Y = x[..., 0], x[..., 1]
    r2 = X * X + Y * Y
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return np.stack([X * rad + 2 * p1 * X * Y + p2 * (r2 + 2 * X * X), Y * rad + p1 * (r2 + 2 * Y * Y) + 2 * p2 * X * Y], -1)


def _undistort(xd, d, iterations=20):
    """_distort's inverse by fixed-point iteration (as OpenCV's undistortPoints; the lenses here are moderate)."""
    k1, k2, p1, p2, k3 = d
    x = np.array(xd, float)
    for _ in range(iterations):
        X, Y = x[..., 0], x[..., 1]
        r2 = X * X + Y * Y
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2 * p1 * X * Y + p2 * (r2 + 2 * X * X)
        dy = p1 * (r2 + 2 * Y * Y) + 2 * p2 * X * Y
        x = np.stack([(xd[..., 0] - dx) / rad, (xd[..., 1] - dy) / rad], -1)
    return x


def _homographies(A, B, m):
    """Least-squares homographies (normalised DLT), one a frame: A, B: F x N x 2 points, m: F x N (1: the point
    counts). Returns F x 3 x 3 taking A's points to B's."""
    def conditioner(P):
        n = m.sum(1, keepdims=True)
        c = (P * m[..., None]).sum(1) / n
        s = np.sqrt(2) / ((np.linalg.norm(P - c[:, None], axis=-1) * m).sum(1) / n[:, 0])
        T = np.zeros((len(P), 3, 3))
        T[:, 0, 0] = T[:, 1, 1] = s
        T[:, :2, 2] = -s[:, None] * c
        T[:, 2, 2] = 1
        return T, (P - c[:, None]) * s[:, None, None]
    Ta, a = conditioner(A)
    Tb, b = conditioner(B)
    x, y, u, v = a[..., 0], a[..., 1], b[..., 0], b[..., 1]
    z, o = np.zeros_like(x), np.ones_like(x)
    r1 = np.stack([-x, -y, -o, z, z, z, u * x, u * y, u], -1) * m[..., None]
    r2 = np.stack([z, z, z, -x, -y, -o, v * x, v * y, v], -1) * m[..., None]
    M = np.einsum("fni,fnj->fij", r1, r1) + np.einsum("fni,fnj->fij", r2, r2)
    _, V = np.linalg.eigh(M)
    Hn = V[:, :, 0].reshape(-1, 3, 3)
    return np.linalg.inv(Tb) @ Hn @ Ta


def _rigidities(H):
    """_rigidity of each of F x 3 x 3 homographies: F x 2."""
    h1, h2 = H[:, :, 0], H[:, :, 1]
    n1, n2 = np.linalg.norm(h1, axis=1), np.linalg.norm(h2, axis=1)
    return np.stack([(h1 * h2).sum(1) / (n1 * n2), (n1 - n2) / (n1 + n2)], -1)


def refine_camera(cam, homographies, corners_px, size_m=SHEET_M, grid=(15, 11), iterations=8, fit_focal=True):
    """As ``refine_corners`` (the template frame's corners corrected so that every frame's homography is a rigid
    plane's, Huber-weighted; here Levenberg-Marquardt), with the lens fitted too: the focal length, and a radial lens (k1, k2 of
    OpenCV's model, the other terms 0) in place of the camera's own, as a plane-target calibration does, from the
    rigidity of the frames alone (no IMU). Each frame's homography (H_norm_pad of the template made from
    ``corners_px``, through ``cam``) gives its correspondences: a grid of the sheet's points, in the frame's pixels
    where they lie inside the image; for a trial lens the frame's homography is the least-squares one of those
    pixels, undistorted by that lens (what aligning the template through it gives, to first order). A frame whose
    sheet is cut by the image's edge counts: where the sheet lies near the edge is where the lens shows.
    ``fit_focal`` False holds the focal length (fitted with the lens, the two trade off where most sheets lie near
    the image's centre: on the Pi frames the joint fit drifts to fx 440-485 px). Returns the corners (px), the median
    frame's rigidity misfit before and after, the correction, and the camera so fitted."""
    S = np.diag([size_m[0] / 2, size_m[1] / 2, 1.0])
    Sinv = np.linalg.inv(S)
    d0 = np.array((list(cam.dist) + [0.0] * 5)[:5], float)
    gx, gy = np.meshgrid(np.linspace(-1, 1, grid[0]), np.linspace(-1, 1, grid[1]))
    Xn = np.stack([gx.ravel(), gy.ravel()], -1)
    F = len(homographies)
    A = np.broadcast_to(Xn, (F, len(Xn), 2)).copy()
    x = np.einsum("fij,nj->fni", np.asarray(homographies, float) @ S, np.c_[Xn, np.ones(len(Xn))])
    x = x[..., :2] / x[..., 2:]
    px = _distort(x, d0) * [cam.fx, cam.fy] + [cam.cx, cam.cy]
    m = ((px[..., 0] >= 0) & (px[..., 1] >= 0) & (px[..., 0] <= cam.width - 1) &
         (px[..., 1] <= cam.height - 1)).astype(float)
    ok = m.sum(1) >= 8
    A, px, m = A[ok], px[ok], m[ok]
    ratio = cam.fy / cam.fx

    def lens(c):
        fx = cam.fx * np.exp(c[4])
        return fx, fx * ratio, np.array([c[5], c[6], 0.0, 0.0, 0.0])

    def per_frame(c):
        fx, fy, d = lens(c)
        xu = _undistort((px - [cam.cx, cam.cy]) / [fx, fy], d)
        return _rigidities(_homographies(A, xu, m) @ _correction(c[:4]) @ Sinv)

    w = np.ones(len(A))

    def resid(c):
        return (per_frame(c) * w[:, None]).ravel()

    # The start: the camera's focal length, and the radial lens nearest the camera's own over the image.
    r_d = np.linspace(0, np.hypot(cam.width, cam.height) / 2 / cam.fx, 50)[1:]
    r_u = np.linalg.norm(_undistort(np.c_[r_d, 0 * r_d], d0), axis=1)
    k = np.linalg.lstsq(np.c_[r_u ** 3, r_u ** 5], r_d - r_u, rcond=None)[0]
    c = np.array([0, 0, 0, 0, 0, k[0], k[1]], float)
    free = [0, 1, 2, 3, 4, 5, 6] if fit_focal else [0, 1, 2, 3, 5, 6]
    before = float(np.median(np.linalg.norm(per_frame(c), axis=1)))
    # Levenberg-Marquardt, the Huber weights (k = 1.5 x the median frame's misfit) set before each round: a frame
    # the first template aligned wrongly, or the rolling shutter sheared far, does not pull the lens.
    for _ in range(5):
        e = np.linalg.norm(per_frame(c), axis=1)
        k_huber = 1.5 * float(np.median(e))
        w = np.sqrt(np.where(e <= k_huber, 1.0, k_huber / np.maximum(e, 1e-12)))
        r = resid(c)
        lam = 1e-3
        for _ in range(iterations):
            J = np.empty((len(r), len(free)))
            for j, kk in enumerate(free):
                e = np.zeros(len(c))
                e[kk] = 1e-6
                J[:, j] = (resid(c + e) - resid(c - e)) / 2e-6
            JtJ, g = J.T @ J, J.T @ r
            stepped = False
            for _ in range(6):
                c2 = c.copy()
                c2[free] -= np.linalg.solve(JtJ + lam * np.diag(np.diag(JtJ) + 1e-12), g)
                r2 = resid(c2)
                if r2 @ r2 < r @ r:
                    c, r, lam, stepped = c2, r2, lam / 3, True
                    break
                lam *= 10
            if not stepped:
                break
    after = float(np.median(np.linalg.norm(per_frame(c), axis=1)))
    # The corrected corners in the template frame's pixels: the old template's (Xn, Yn) of the new corners, through
    # the camera it was made with (pixels are the frame's own, whatever the lens model).
    q0 = np.array([cam.undistort(list(p)) for p in corners_px], float)
    sq = np.array([[-1, 1, 1], [1, 1, 1], [1, -1, 1], [-1, -1, 1]], float).T
    xq = _square_h(q0) @ _correction(c[:4]) @ sq
    corners = [list(cam.distort(list(p))) for p in (xq[:2] / xq[2]).T]
    fx, fy, d = lens(c)
    out = _core.Camera(fx, fy, cam.cx, cam.cy, d.tolist(), cam.width, cam.height)
    out.response = cam.response
    return corners, before, after, c[:4], out


def _homographies_of_frames(folder, cam, pad):
    """Every frame aligned with the template from the whole frame, the last found outline the next frame's start:
    the H_norm_pad of each frame found, and whether it has the whole sheet (all 9 points) in view."""
    Hs, whole = [], []
    prior = None
    for name in sorted(glob.glob(os.path.join(folder, "*.jpg"))):
        img = _core.imread(name)
        box = _core.Box(0, 0, cam.width, cam.height)
        m = _core.match_template(img, box, cam, pad, _core.TemplateOptions(), prior)
        if m.obs.found:
            Hs.append(np.asarray(m.H_norm_pad))
            whole.append(len(m.obs.points) == 9)
            prior = np.asarray(m.obs.corners)
        else:
            prior = None
    return Hs, whole


def make_pad(data_dir, out_dir, refine=True, lens="radial", passes=1) -> tuple[str, dict]:
    """The template pad file, made from TEMPLATE_FRAME by ``padpose pad-from-photo`` with the sheet's corners
    read off it by eye, then (``refine``) with those corners moved, and the camera refitted, so that the
    homographies of the frames the first template aligns on are rigid planes' (no IMU data is used): first the
    focal length, the camera's own lens kept, on the frames with the whole sheet in view (``refine_corners``); then
    with ``lens`` "radial" (``lens`` "focal": not) a radial lens (k1, k2) in place of the camera's own, the focal
    length held, on every frame found (``refine_camera``), in ``passes`` rounds, each aligning the frames with the
    last round's template and camera (the fit is to first order in the lens's change).
    The camera so fitted is written beside the pad file (``info["camera"]``; the data set's own without
    ``refine``). Returns the pad file's path and what the refinement did."""
    if lens not in ("radial", "focal"):
        raise ValueError(f"lens must be 'radial' or 'focal', not {lens!r}")
    folder = os.path.join(str(data_dir), "helipad-picam")
    cam = _core.load_camera(os.path.join(folder, "camera.yaml"))
    out = os.path.join(str(out_dir), "helipad_picam.yaml")
    _pad_from_photo(data_dir, out, TEMPLATE_CORNERS)
    info = {"corners_px": TEMPLATE_CORNERS, "camera": os.path.join(folder, "camera.yaml"), "focal_scale": 1.0}
    if not refine:
        return out, info
    cam_path = os.path.join(str(out_dir), "camera_fitted.yaml")
    # The focal length on the frames with the whole sheet in view (the data set's lens kept).
    Hs, whole = _homographies_of_frames(folder, cam, _core.load_pad(out))
    full = [H for H, w in zip(Hs, whole) if w]
    corners, before, after, c, fs = refine_corners(cam, full, TEMPLATE_CORNERS)
    cam = focal_scaled(cam, fs)
    frames = len(full)
    _core.save_camera(cam, cam_path)
    _pad_from_photo(data_dir, out, corners, cam_path)
    info.update({"focal_frames": frames, "focal_correction": c.tolist(), "focal_rigidity": [before, after]})
    # Then (radial) the lens, the focal length held, on every frame found.
    lens_before = None
    for _ in range(passes if lens == "radial" else 0):
        Hs, whole = _homographies_of_frames(folder, cam, _core.load_pad(out))
        corners, b, after, c, cam = refine_camera(cam, Hs, corners, fit_focal=False)
        lens_before = b if lens_before is None else lens_before
        frames = len(Hs)
        _core.save_camera(cam, cam_path)
        _pad_from_photo(data_dir, out, corners, cam_path)
    fitted = cam
    if lens == "radial":
        info["lens_rigidity"] = [lens_before, after]
    info.update({"frames": frames, "rigidity_before": before, "rigidity_after": info["focal_rigidity"][1], "corners_px": corners,
                 "correction": c.tolist(), "focal_scale": fs, "camera": cam_path, "lens": lens,
                 "fx": fitted.fx, "fy": fitted.fy, "dist": list(fitted.dist)})
    return out, info


def in_view_frames(n: int) -> list[bool]:
    """IN_VIEW as one flag a frame."""
    return [any(lo <= i <= hi for lo, hi in IN_VIEW) for i in range(n)]


def evaluate(data_dir, pad_path, progress=None, pose_options=None, camera=None) -> PicamResult:
    """Every frame through the pipeline and vision against the IMU; ``camera``: the camera file (``make_pad``'s
    ``info["camera"]``; default the data set's own)."""
    from ..pipeline import Pipeline, WholeFrame

    folder = os.path.join(str(data_dir), "helipad-picam")
    cam = _core.load_camera(camera or os.path.join(folder, "camera.yaml"))
    pad = _core.load_pad(pad_path)
    imu = read_imu(os.path.join(folder, "eulang.txt"))
    names = sorted(glob.glob(os.path.join(folder, "*.jpg")))
    pipe = Pipeline(cam, pad, detector=WholeFrame(), pose_options=pose_options)
    times, ups, corners, ms, frame_of = [], [], [], [], []
    shape = None
    for k, name in enumerate(names):
        img = _core.imread(name)
        shape = np.asarray(img).shape
        res = pipe.process(img)
        ms.append(sum(res.ms.values()))
        if res.found:
            times.append(capture_time(name))
            frame_of.append(k)
            ups.append(np.asarray(res.pose.R_cam_pad)[:, 2])
            corners.append(np.asarray(res.observation.corners))
        else:
            corners.append(None)
        if progress:
            progress(k + 1, len(names))
    fit = fit_mount_and_clock(times, ups, imu)
    view = in_view_frames(len(names))
    found_in_view = sum(1 for c, v in zip(corners, view) if v and c is not None)
    in_view_fit = np.array([view[frame_of[i]] for i in fit.used_index], bool)
    return PicamResult(len(names), len(times), int(sum(view)), found_in_view, fit, float(np.median(ms)), names,
                       [c is not None for c in corners], fit.angle_deg[in_view_fit])


__all__ = ["make_pad", "evaluate", "in_view_frames", "PicamResult", "TEMPLATE_CORNERS"]
