# padpose run --config FILE: every key with its default. Flags of `padpose run` override these.

# frames: picam, /dev/videoN or N (V4L2), a GStreamer pipeline ending in appsink, a video file or an image folder
source: "picam"
# a file or folder source plays as fast as it can instead of at its own frame rate
fast: false
# camera frame rate to ask for, or the rate of an image folder without times in its names (0: the source's own)
fps: 0.0
# capture width to ask a camera for, px (0: its default)
width: 0
# capture height to ask a camera for, px (0: its default)
height: 0
# camera calibration: an OpenCV YAML file (padpose calibrate writes one) or a preset name
camera: "rpi_v2_640x480"
# landing pad: a pad YAML file or a preset name; several, comma-separated, are looked for in turn until one is confirmed, and the loop then lands on that one (pads must differ in their colours or kind: two pads alike but for their size cannot be told apart)
pad: "paper"
# corner method: lines (sub-pixel, colour-labelled), paper (the seed paper's Canny+Hough+Harris) or sharp (Sharp et al.: threshold, components, convex corners)
method: "lines"
# R_body_cam: camera-frame vectors to body FRD (default: looking down, image top to the nose)
mount: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
# camera centre relative to the vehicle's reference point in body FRD, m
camera_offset_m: [0.0, 0.0, 0.0]

gimbal:
  # the camera is on a MAVLink gimbal (protocol v2): its rotation at each frame's capture time comes from GIMBAL_DEVICE_ATTITUDE_STATUS (asked for at 50 Hz), interpolated like the vehicle's attitude, instead of from `mount`; a frame without a fresh gimbal attitude sends nothing
  enabled: false
  # component whose GIMBAL_DEVICE_ATTITUDE_STATUS is used: 1 = the autopilot relaying its gimbal's (stamped on the autopilot's clock), 154 = a gimbal on this link itself (stamped on arrival)
  component: 1
  # the gimbal attitude describes this long before its timestamp, s (the gimbal's own reporting delay)
  latency_s: 0.0
  # a gimbal sample older than this before the capture time is stale, s
  max_hold_s: 0.1
  # a frame taken while the gimbal turns faster than this sends nothing, deg/s (its rotation at capture is then only as good as the timing: 10 ms at 90 deg/s is 0.9 deg)
  max_rate_dps: 30.0
  # off: someone else points the gimbal; track: padpose points it (MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW to the autopilot) at the pad it tracks, and before a track at activation.land_at when given
  point: "off"
  # how often padpose sends the gimbal a new pointing, Hz
  point_hz: 10.0

mavlink:
  # pymavlink connection: udpout:HOST:PORT, udpin:0.0.0.0:PORT, tcp:HOST:PORT or /dev/serial0,921600
  url: "udpout:127.0.0.1:14550"
  # LANDING_TARGET convention: ardupilot (MAV_FRAME_BODY_FRD) or px4 (MAV_FRAME_LOCAL_NED, absolute)
  autopilot: "ardupilot"
  # our MAVLink system id (usually the vehicle's)
  source_system: 1
  # our MAVLink component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER)
  source_component: 191
  # the autopilot's system id (messages from others are ignored)
  target_system: 1
  # file with the MAVLink 2 signing key: 64 hex characters, 32 raw bytes, or a passphrase (SHA-256, as MAVProxy's `signing setup`); null: unsigned
  signing_key: null
  # ask the autopilot for the messages the loop needs (MAV_CMD_SET_MESSAGE_INTERVAL, else REQUEST_DATA_STREAM) on every link-up and restart, and warn when one stays below what the loop needs
  request_streams: true
  # ATTITUDE rate to ask for, Hz (the loop needs at least 50: attitude is interpolated at each frame's capture time)
  attitude_hz: 100.0
  # also send TARGET_RELATIVE (MAVLink development dialect, id 511) for PX4's Vision Target Estimator: the pad in the camera frame at capture, pos_std from the pose covariance, the camera's attitude at capture (q_sensor)
  target_relative: false
  # nothing from the autopilot for this long: the link is lost and reopened, s
  link_timeout_s: 3.0

activation:
  # when to look for the pad: always, gps (within activation.within_m of activation.land_at; latched), autopilot_mode (while in one of activation.modes) or gps_or_mode
  mode: "always"
  # landing point [lat, lon] in degrees for activation.mode gps
  land_at: null
  # horizontal distance to land_at that starts detection, m
  within_m: 20.0
  # flight modes that start detection: LAND, RTL (ArduPilot copter custom_mode 9, 6; PX4 AUTO.LAND, AUTO.RTL) or other names padpose.mavlink.flight_mode_name gives
  modes: ["LAND", "RTL"]

detector:
  # ONNX detector model (null: the bundled one); whole-frame: no detector, the pad stage searches the whole frame and the tracker holds the pad (a template or marker pad without a trained detector); truth:FILE takes boxes from a simulator truth file (tests)
  model: null
  # boxes the detector scores at least this (or the model's own threshold, when lower) are candidates; the corner stage verifies each (uniform quadrant colours, straight sides, reprojection) and refuses pad-free ones (1.0: the model's threshold only)
  min_score: 0.4
  # candidate boxes a frame the corner stage tries at most, best score first, until one is a pad
  candidates: 3
  # run the detector at least every N frames while the pad is held (0: only when lost)
  max_tracked: 0

attitude:
  # constrain the pose with the autopilot's roll and pitch at capture time
  use_for_pose: true
  # send nothing for a frame without a trusted attitude at its capture time
  require: true
  # 1-sigma of the autopilot's roll and pitch, deg: the weight of the pose's attitude prior, and the target's uncertainty when it is rotated into NED with them
  sigma_deg: 1.0
  # wait this long for an attitude sample newer than the capture time, s
  wait_s: 0.03
  # an attitude sample older than this before the capture time is stale, s
  max_hold_s: 0.1

gates:
  # RMS reprojection error above this: frame not believed, px
  max_reprojection_px: 2.0
  # pad nearer than this along the optical axis, or behind the camera: not believed, m
  min_distance_m: 0.2
  # pad farther than this: not believed, m
  max_distance_m: 100.0
  # shortest pad side in the image below this: too small to trust, px
  min_pad_px: 16.0
  # autopilot roll or pitch beyond this: attitude not believed, deg
  max_tilt_deg: 45.0
  # vision and autopilot disagree on down by more than this: not believed, deg
  max_gravity_error_deg: 10.0
  # a frame not yet sent this long after its capture (the loop fell behind the camera) sends nothing: the filter would predict too far, s
  max_age_s: 0.5

filter:
  # Kalman filter white acceleration 1-sigma, m/s^2 (a copter's manoeuvres while landing)
  accel_sigma: 2.0
  # a new track's velocity 1-sigma, m/s (the pad is nearly still in NED: a landing's descent)
  init_vel_sigma: 1.0
  # lower bound on a measurement's 1-sigma per axis, m (model error)
  meas_sigma_floor: 0.02
  # innovation Mahalanobis^2 above this is a jump (16.266: 99.9 % for 3 dof)
  gate_chi2: 16.266
  # no accepted measurement for this long drops the track, s
  max_gap_s: 1.0
  # this many rejected measurements in a row drop the track
  reset_after: 5
  # measurements a new track needs before anything is sent
  confirm: 2
  # the pad moves (a ship's deck): the target at the send time is the track's own prediction; otherwise the vehicle's displacement since capture (its LOCAL_POSITION_NED) moves the capture-time estimate there
  pad_moves: false

log:
  # folder for flight logs (one sub-folder per run); null: no log
  dir: null
  # also keep the frames: none, jpg or png (one file each; png replays exactly) or video (MJPG .avi)
  save_frames: "none"
  # the log is fsync-ed to disk at least this often, s (a power cut loses at most this much; a killed process loses nothing: each record reaches the operating system as it is made)
  flush_s: 0.5

# print one table row every N frames (0: none)
print_every: 1
