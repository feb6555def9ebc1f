"""Vision for the tip camera (``docs/camera.md``): camera files in the ROS
``camera_info`` convention with the camera's pose in frame A, the yellow-ball
detector, triangulation, calibration boards and OpenCV calibration. Pure
NumPy / OpenCV, no Drake systems; the Drake side (rendering, the
``TipTracker`` LeafSystem) lives in :mod:`softarm_drake.sensors`."""
