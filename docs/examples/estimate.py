"""padpose from Python: render a frame with known truth, find the pad, solve the camera's pose."""
import numpy as np

import padpose
from padpose.pipeline import estimate_frame
from padpose.sim import pose_from_attitude, render_frame

camera = padpose.camera_preset("rpi_v2_640x480")  # or padpose.load_camera("camera.yaml")
pad = padpose.pad_preset("paper")                  # 1.42 x 1.12 m, red blue white black

# A frame 8 m above the pad, 0.5 m to its right, rolled 2 deg and pitched -1 deg (what a camera would see).
R_pad_cam, position = pose_from_attitude(8.0, 0.5, 0.0, yaw_rad=0.4, pitch_rad=np.radians(-1), roll_rad=np.radians(2))
image, truth = render_frame(camera, pad, R_pad_cam, position, seed=1)

# The box would come from the detector (padpose.detect.Detector().detect(image)); here: the truth box.
attitude = padpose.Attitude(np.radians(2), np.radians(-1), 0.0)  # roll, pitch from the autopilot
result = estimate_frame(image, truth["bbox"], camera, pad, attitude)
print("found:", result.found)
print("camera in the pad frame: %.3f %.3f %.3f m (truth %.3f %.3f %.3f)" % (*result.pose.position_m, *position))
print("pad centre in the camera frame: %.3f %.3f %.3f m" % tuple(result.pose.t_cam_pad))
