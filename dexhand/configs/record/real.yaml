# `dexhand record --preset real`: a webcam drives the real hand on its servo bus
# (give the port: -- --robot.port=/dev/ttyUSB0). Same dataset layout as the sim preset.
robot.type: dexhand
robot.reconnect_s: 30  # a lost port (adapter reset) is retried for 30 s; the cut episode re-recorded
teleop.type: dexhand_gesture
teleop.source: webcam:0
teleop.realtime: true
dataset.fps: 30
dataset.episode_time_s: 10
dataset.reset_time_s: 5
dataset.num_episodes: 10
dataset.push_to_hub: false
dataset.video: true
dataset.no_stamp: true
play_sounds: false
