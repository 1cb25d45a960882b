# Hand-labelled gestures of ../shared/data/human_hand_video.mp4 (621 frames, 30 fps, a right
# hand filmed from the palm side), used by tests/teleop/test_retarget.py and
# benchmarks/bench_retarget.py. Frame ranges are inclusive, 0-based.
#
# How they were found: the thumb-tip-to-fingertip distances of the MediaPipe world keypoints
# (outputs/keypoints/human_hand_video.npy, from `dexhand track`) were printed for every frame;
# each pinch shows as a plateau of one distance at 20-40 mm with sharp edges (e.g. thumb-index
# 54 -> 33 mm between frames 308 and 309, 29 -> 59 mm between 333 and 334). Every plateau edge
# and each open-hand range was then checked on the video frames themselves (contact visible
# at 309, 333, 360, 380, 409, 426; no contact at 308, 334, 359, 381, 408, 427). The video also
# shows a thumb-to-pinky pinch (451-475, no robot counterpart), held fists (256-279, 608-620;
# while the hand closes and opens, 252-255, 280 and 605-606, the thumb tip passes within
# 10-25 mm of the index tip with the index still half extended: those frames read as brief
# index pinches, an ambiguous gesture, and are not labelled),
# single-finger folds (60-75 index, 105-125 middle, 155-175 ring, 205-225 pinky) and the
# thumb folded across the palm (15-32, 505-522).
pinches:
  index: [309, 333]
  middle: [360, 380]
  ring: [409, 426]
open:
  - [0, 12]
  - [36, 52]
  - [130, 150]
  - [230, 248]
  - [285, 305]
  - [338, 352]
  - [384, 405]
  - [430, 447]
  - [480, 497]
  - [530, 545]
  - [580, 600]
fist:
  - [256, 279]
  - [608, 620]
pinky_pinch: [451, 475]
