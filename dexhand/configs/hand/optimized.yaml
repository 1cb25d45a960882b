# The best design found so far (issue 11): three chained searches of `dexhand design optimize
# --link-lengths --joint-zeros`, 40 min in all on a loaded 2-core CPU: 12 min from the default
# (seed 0; the video then scored at every 3rd frame, saturation weight 0.15), 14 min from that
# (--start, seed 1, every frame), 14 min from that (seed 2, saturation weight 0.5). Its report
# against the packaged default: `dexhand design report --config dexhand/configs/hand/optimized.yaml
# --out DIR` (thumb tip error on the shared video 4.85 mm vs 14.07; pinch frames with a thumb
# joint near a limit 1.6 % vs 62.5 %). Use it anywhere a hand config is taken, e.g.
# `--robot.hand_config=dexhand/configs/hand/optimized.yaml`.
#
# A DexHand design written by `dexhand design optimize` (see dexhand/design/).
# Everything but the palm layout (and, with --link-lengths / --joint-zeros, the link
# lengths / the thumb links' mounting angles) is the packaged default's: joint names,
# order, limits and servo IDs are unchanged.
#
# optimiser: scipy.optimize.differential_evolution
# seed: 2
# budget_minutes: 14.0
# seconds: 840.6
# evaluations: 1221
# stopped: budget (time)
# score_default: 54.9541
# score_best: 7.9072
# variables: thumb_x=38.2, thumb_y=11.5, thumb_z=9.1, thumb_rx=41.2, thumb_ry=-24.7, thumb_rz=7.1, finger_spacing=32.5, finger_splay=1.5, finger_drop=-0.8, finger_row2_a=40.66, finger_row4_a=45.9, finger_row5_a=62.99, thumb_row3_d=51.33, thumb_row4_a=65.63, thumb_row5_a=69.85, thumb_rot_zero=-25.4, thumb_ip_zero=-23.3
name: dexhand
units: {length: mm, angle: deg}
convention: convention
conventions:
  convention:
    finger: [-1, 1, 1, 1]
    thumb: [1, 1, 1, 1]
  literal:
    finger: [1, 1, 1, 1]
    thumb: [1, 1, 1, 1]
dh_tables:
  finger:
  - {d: 17.0, a: 0.0, alpha: 90.0, offset: 0.0}
  - {d: 0.0, a: 40.66, alpha: -90.0, offset: 90.0}
  - {d: 0.0, a: 16.0, alpha: -90.0, offset: 0.0}
  - {d: 0.0, a: 45.9, alpha: 0.0, offset: 0.0}
  - {d: 0.0, a: 62.99, alpha: 0.0, offset: 0.0}
  thumb:
  - {d: 17.0, a: 24.34, alpha: 0.0, offset: 90.0}
  - {d: -36.0, a: 0.0, alpha: -90.0, offset: -90.0}
  - {d: 51.33, a: 0.0, alpha: 90.0, offset: 64.6}
  - {d: 0.0, a: 65.63, alpha: 0.0, offset: 90.0}
  - {d: 0.0, a: 69.85, alpha: 0.0, offset: -23.3}
limits:
  finger:
  - [-10, 100]
  - [-90, 90]
  - [-10, 100]
  - [-10, 100]
  thumb:
  - [0, 90]
  - [-10, 100]
  - [-10, 100]
  - [-10, 100]
c_hand_finger:
  dh_table: finger
  limits:
  - [-90, 90]
  - [-10, 100]
  - [-10, 100]
  - [-10, 100]
joint_names:
  finger: ['{f}_mcp_flex', '{f}_mcp_abd', '{f}_pip', '{f}_dip']
  thumb: [thumb_cmc_abd, thumb_cmc_rot, thumb_mcp, thumb_ip]
chains:
- name: index
  type: finger
  servo_ids: [1, 2, 3, 4]
  base:
    origin: [0.0, 32.5, 95.8]
    x: [0.9999999999999999, 0.0, 0.0]
    y: [0.0, 0.9996573249755573, -0.026176948307873153]
    z: [0.0, 0.026176948307873153, 0.9996573249755573]
- name: middle
  type: finger
  servo_ids: [5, 6, 7, 8]
  base:
    origin: [0.0, 0.0, 95.0]
    x: [1.0, 0.0, 0.0]
    y: [0.0, 1.0, 0.0]
    z: [0.0, 0.0, 1.0]
- name: ring
  type: finger
  servo_ids: [9, 10, 11, 12]
  base:
    origin: [0.0, -32.5, 95.8]
    x: [0.9999999999999999, 0.0, 0.0]
    y: [0.0, 0.9996573249755573, 0.026176948307873153]
    z: [0.0, -0.026176948307873153, 0.9996573249755573]
- name: thumb
  type: thumb
  servo_ids: [13, 14, 15, 16]
  base:
    origin: [38.2, 11.5, 9.1]
    x: [0.23058351534718946, 0.6925000565757324, -0.6835750976247887]
    y: [-0.36613363812941035, 0.7126247010102416, 0.5984247609684827]
    z: [0.9015416803899053, 0.11229295237311648, 0.4178670738010768]
servos:
  feetech-sts: {model: sts3215, protocol: 0}
  feetech-scs: {model: scs0009, protocol: 1}
  dynamixel: {model: xl330-m288, protocol: 2}
dynamics: {kp: 10.0, damping: 0.35, armature: 0.002, force_limit: 1.5, velocity_limit: 6.0}
