# `dexhand record --preset sim_expert --task grasp_hold`: the scripted expert of an object task
# (dexhand_expert) drives the MuJoCo twin, which renders the palm camera and draws a new object
# each episode (scene seed = robot.scene_seed + episode index).
# The camera is stored as a LeRobot video (lerobot's default codec); `dexhand train` decodes
# each frame once into the dataset's frame cache (dexhand/lerobot_ext/frame_cache.py).
# `dexhand record` adds the dataset name/root, the task text and --resume=true when the dataset
# already exists; it sets robot.task from --task. Options after `--` override these.
robot.type: dexhand_sim
robot.camera: palm  # a close-up of the palm, where the object lies
teleop.type: dexhand_expert
dataset.fps: 30
dataset.episode_time_s: 5
dataset.reset_time_s: 0
dataset.num_episodes: 50
dataset.push_to_hub: false
dataset.video: true
dataset.no_stamp: true
play_sounds: false
