"""Applications of a calibrated camera (paper Sec. 3.6).

* :mod:`wildcam.apps.restore` -- crop/resize detection and restoration of photos, with the
  original K known (Case 1) or not (Case 2);
* :mod:`wildcam.apps.edit_geometry` -- the same in K alone: ``delta_K``, the edit's box, the
  tolerances;
* :mod:`wildcam.apps.pointcloud` -- depth-map readers, back-projection with K, binary PLY;
* :mod:`wildcam.apps.two_view` -- two-view relative pose with per-image intrinsics;
* :mod:`wildcam.apps.uncalibrated_pose` -- the pose of two photos from unknown cameras
  (``wildcam pose``): known K or a calibration each, one camera or two, refinement, pose;
* :mod:`wildcam.apps.focal_refinement` -- two focal lengths refined with the matches.

Each takes :class:`~wildcam.camera.Intrinsics` (an estimate from
:class:`~wildcam.calibrator.Calibrator` or a known K), or a calibration function, and loads no
network. This package imports none of them eagerly: import the module you need.
"""
