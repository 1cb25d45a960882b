# Retargeting preset (teleop/retargeter.py, RetargetConfig). Lengths in mm of the robot hand,
# angles in radians. Objective per frame (paper eq. (1)):
#   sum_i w_i || alpha f_i^H - f_i^R(q) ||^2 + beta || q - q_prev ||^2,  q within the limits.
retargeter:
  alpha: null            # human -> robot scale; null: robot hand size / human hand size
  human_size: null       # m; null: median of the first size_frames frames' hand sizes
  size_frames: 30
  beta: 100.0            # mm^2 per rad^2 of step from the previous frame's solution
  palm_weight: 1.0       # fingertip-to-palm (wrist) TSVs
  phalanx: [dip]         # fingertip-to-phalanx TSVs: any of mcp, pip, dip
  phalanx_weight: 0.05
  thumb_weight: 1.0
  pinch: true            # thumb-to-fingertip pinch terms (teleop/pinch.py)
  pinch_weight: 30.0
  pinch_min: 0.001
  pinch_thresholds:      # three gates, multiplied (teleop/pinch.py); fractions of the hand size
    close: 0.20          # distance: thumb tip to the fingertip, full pinch below
    open: 0.27           # ... no pinch above
    nearest_full: 0.8    # nearest: that distance over the thumb's distance to the next tip
    nearest_zero: 1.15
    # shape: a small network's logit on the finger's geometry, fitted on real tracked hands
    # (scripts/fit_pinch_model.py --write); 0 below shape_zero, full above shape_full
    shape_model: pinch_shape_model.json
    shape_zero: -1.0
    shape_full: 1.0
  pinch_anchors:         # a pinch moves both digits' targets from a person's pinch to the robot's
    # robot_mm: the robot's pinch place of the finger (the pinch_object places, palm frame);
    # human: where real people's pinch of it meets, hand sizes (ASL 9/8/7 dev photos, mean)
    index: {robot_mm: [88.0, 44.0, 124.0], human: [0.318, 0.101, 0.588]}
    middle: {robot_mm: [118.0, 66.0, 30.0], human: [0.298, -0.027, 0.574]}
    ring: {robot_mm: [86.0, 70.0, 140.0], human: [0.292, -0.071, 0.517]}
  # A held pinch takes the robot's own pinch of that finger (pads facing), moved as the
  # anchors move it (retarget/postures.py; the table: scripts/fit_pinch_postures.py)
  pinch_postures: pinch_postures.json
  # A finger curled past the first angle (MCP + PIP + DIP, degrees) blends its targets toward
  # the robot's points at the person's joint angles, wholly from the second; a finger pinching
  # or near the thumb tip is spared (retarget/curl.py: this robot's fingers curl deeper over
  # its palm than a scaled human finger can; real people's straight fingers curl 53-78
  # degrees at their 95th percentiles)
  curl_follow_deg: [90.0, 140.0]
  curl_abd_gain: 2.0
  seed_chains: [index, middle, ring, thumb]   # may restart from a joint-grid seed table
  seed_above: 200.0      # mm^2: ... when the warm-start objective is above this
  seed_every: 5          # after a seed that did not help, solves to wait before another
  restart_above: 10000.0 # mm^2: a pinch solve ending above this is tried again from the open hand
                         # (20000 before: a ring pinch right after a middle pinch held 18 mm short)
  seed_steps: 6          # grid points per joint of the seed tables
  max_evals: 30          # objective evaluations per group solve
  max_time_ms: 20.0      # per frame, all groups (a safety net: a 30 fps loop has 33 ms)
  xtol: 0.05             # on the scaled variables (about sqrt(mm^2) of objective)
  ftol_abs: 0.05         # mm^2
  ftol_rel: 0.0001
  stop_decrease: 0.5     # mm^2: a solve is done when the Gauss-Newton model predicts less gain
  skip_decrease: 1.0     # mm^2: ... and keeps the warm start (no NLopt call) below this
