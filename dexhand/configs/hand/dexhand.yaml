# DexHand: the single description of the hand that every part of the stack reads.
# Lengths in mm, angles in degrees. Standard Denavit-Hartenberg:
#   T_i = Rz(theta_i + offset_i) . Tz(d_i) . Tx(a_i) . Rx(alpha_i)
# Row 1 of each table is a fixed base offset (its joint is locked at 0); rows 2..5 are the
# actuated joints q2..q5. Source: the paper's DH tables and Table III (SPEC §1).
name: dexhand
units: {length: mm, angle: deg}

# Sign convention. "convention": every flexion joint (finger q2, q4, q5; thumb q4, q5) is
# positive toward the palm; this flips finger q2's rotation axis relative to the printed
# table. "literal": the table exactly as printed (finger q2 then bends away from the palm).
# Each entry lists, per chain, the sign applied to q2..q5 (theta_i = offset_i + sign_i * q_i).
convention: convention
conventions:
  convention:
    finger: [-1, 1, 1, 1]
    thumb: [1, 1, 1, 1]
  literal:
    finger: [1, 1, 1, 1]
    thumb: [1, 1, 1, 1]

dh_tables:
  finger:   # index, middle, ring (identical)
    - {d: 17.0,  a: 0.0,   alpha: 90.0,  offset: 0.0}
    - {d: 0.0,   a: 47.0,  alpha: -90.0, offset: 90.0}
    - {d: 0.0,   a: 16.0,  alpha: -90.0, offset: 0.0}
    - {d: 0.0,   a: 52.13, alpha: 0.0,   offset: 0.0}
    - {d: 0.0,   a: 70.0,  alpha: 0.0,   offset: 0.0}
  thumb:
    - {d: 17.0,  a: 24.34, alpha: 0.0,   offset: 90.0}
    - {d: -36.0, a: 0.0,   alpha: -90.0, offset: -90.0}
    - {d: 46.12, a: 0.0,   alpha: 90.0,  offset: 90.0}
    - {d: 0.0,   a: 60.51, alpha: 0.0,   offset: 90.0}
    - {d: 0.0,   a: 63.37, alpha: 0.0,   offset: 0.0}

# Joint limits of q2..q5 in degrees (Table III). q1 is fixed at 0.
limits:
  finger: [[-10, 100], [-90, 90], [-10, 100], [-10, 100]]
  thumb:  [[0, 90], [-10, 100], [-10, 100], [-10, 100]]

# The paper's comparison finger ("C-Hand", intersecting MCP axes). The paper gives no DH
# table for it: it uses the finger's table with these limits (said wherever it is reported).
c_hand_finger:
  dh_table: finger
  limits: [[-90, 90], [-10, 100], [-10, 100], [-10, 100]]

# Joint names of q2..q5 per chain type; "f" is replaced by the finger's name.
joint_names:
  finger: ["{f}_mcp_flex", "{f}_mcp_abd", "{f}_pip", "{f}_dip"]
  thumb: ["thumb_cmc_abd", "thumb_cmc_rot", "thumb_mcp", "thumb_ip"]

# Palm frame: origin at the wrist, +z from the wrist toward the fingers, +y toward the thumb
# side (right hand), +x the palm normal pointing out of the palm. Each chain's DH base frame
# is given by its origin (mm) and its axes expressed in palm coordinates.
# Chains are listed in servo-ID order; that order is the joint order everywhere.
chains:
  - name: index
    type: finger
    servo_ids: [1, 2, 3, 4]
    base: {origin: [0.0, 45.0, 95.0], x: [1, 0, 0], y: [0, 1, 0], z: [0, 0, 1]}
  - name: middle
    type: finger
    servo_ids: [5, 6, 7, 8]
    base: {origin: [0.0, 0.0, 95.0], x: [1, 0, 0], y: [0, 1, 0], z: [0, 0, 1]}
  - name: ring
    type: finger
    servo_ids: [9, 10, 11, 12]
    base: {origin: [0.0, -45.0, 95.0], x: [1, 0, 0], y: [0, 1, 0], z: [0, 0, 1]}
  - name: thumb
    type: thumb
    servo_ids: [13, 14, 15, 16]
    base: {origin: [25.0, 15.0, 30.0], x: [0, 0, -1], y: [0, 1, 0], z: [1, 0, 0]}

# Servo bus. Models are lerobot motor model names (Feetech: sts3215, scs0009; Dynamixel:
# xl330-m288, xm430-w350, ...); one model for all 16 unless overridden per joint.
servos:
  feetech-sts: {model: sts3215, protocol: 0}
  feetech-scs: {model: scs0009, protocol: 1}
  dynamixel: {model: xl330-m288, protocol: 2}

# Servo and joint dynamics, SI units: the one source for the MuJoCo sim (dexhand_sim, the task
# suite) and the exported MJCF/URDF. Each joint has a position servo,
# torque = kp (target - q) clipped to +-force_limit, plus joint damping and armature.
# Measured on a 40 degree step of all joints at 30 Hz: kp 10 with damping 0.35 overshoots by
# 0.04 degrees and is within 1 degree after 5 ticks (kp 3 with damping 0.05 overshot by 15.7).
# The force limit, an STS3215's stall torque, is reached at 8.6 degrees of error, so large steps
# slew at a bounded speed like a bus servo.
dynamics:
  kp: 10.0             # N m / rad, position-loop gain
  damping: 0.35        # N m s / rad, joint damping
  armature: 0.002      # kg m^2, reflected rotor inertia
  force_limit: 1.5     # N m, servo torque limit (URDF <limit effort>)
  velocity_limit: 6.0  # rad / s, URDF <limit velocity> only (the MuJoCo model does not clip speed)
