# `dexhand record --preset sim`: the gesture teleoperator drives the MuJoCo twin.
# Keys are lerobot-record options; `dexhand record` adds the dataset name/root, the task text
# and --resume=true when the dataset already exists. Options after `--` override these.
robot.type: dexhand_sim
teleop.type: dexhand_gesture
teleop.source: synthetic
dataset.fps: 30
dataset.episode_time_s: 5
dataset.reset_time_s: 2
dataset.num_episodes: 10
dataset.push_to_hub: false
dataset.video: true
dataset.no_stamp: true
play_sounds: false
