# `dexhand record --preset sim_operator --task grasp_hold`: the gesture teleoperator
# (dexhand_gesture) fed by the synthetic operator, who looks at the object scene and forms the
# human hand pose a person would; human keypoints -> filter -> retargeting -> dexhand_sim, which
# renders the palm camera and draws a new object each episode. The human keypoints are stored
# in the dataset (teleop.human_keypoints). Options after `--` override these.
robot.type: dexhand_sim
robot.camera: palm  # a close-up of the palm, where the object lies
teleop.type: dexhand_gesture
teleop.source: operator
dataset.fps: 30
dataset.episode_time_s: 5
dataset.reset_time_s: 0
dataset.num_episodes: 50
dataset.push_to_hub: false
dataset.video: true
dataset.no_stamp: true
play_sounds: false
