# A hand-written scene: three bins, the yellow block to move, six distractors in all
# (the two other bins and four loose objects). World frame: origin at the UR5's base on the
# table top, x away from the robot. Run it with:
#   pick-to-bin --scenario stack/scenarios/three_bins.yaml
seed: 0
bins:
  - {name: red, x: 0.52, y: 0.30, yaw: 0.4, rgba: [0.85, 0.15, 0.12, 1.0]}
  - {name: blue, x: 0.58, y: -0.05, yaw: -0.2, rgba: [0.15, 0.30, 0.85, 1.0]}
  - {name: green, x: 0.42, y: -0.38, yaw: 1.2, rgba: [0.20, 0.70, 0.25, 1.0]}
target_bin: 1
object: {name: object, x: 0.35, y: 0.05, yaw: 0.3, rgba: [0.95, 0.85, 0.10, 1.0]}
# What the operator asks for ("the yellow box"); perception finds it by this among the rest.
pick: {rgb: [0.95, 0.85, 0.10], shape: box}
distractors:
  - {name: can, shape: cylinder, size: [0.05, 0.05, 0.06], x: 0.30, y: 0.25, rgba: [0.6, 0.6, 0.65, 1.0]}
  - {name: red_cube, size: [0.04, 0.04, 0.04], x: 0.28, y: -0.18, rgba: [0.8, 0.2, 0.2, 1.0]}
  - {name: brick, size: [0.06, 0.03, 0.03], x: 0.70, y: 0.18, yaw: 0.7, rgba: [0.5, 0.3, 0.2, 1.0]}
  - {name: puck, shape: cylinder, size: [0.06, 0.06, 0.03], x: 0.72, y: -0.30, rgba: [0.1, 0.1, 0.1, 1.0]}
