"""Camera sources and AprilTag tracking of the limb tip (no Textual here).

cameras      VideoSource (camera / video file), SyntheticCamera, write_video
calibration  CameraIntrinsics, checkerboard calibrate(), save/load JSON
tracker      TagDetector (safe release), RestTracker, Tracker, TrackPoint
runner       TrackerRunner: camera + detector in a child process, results by queue
track_cli    `smatui track`;  calib_cli: `smatui camera-calib`
"""
