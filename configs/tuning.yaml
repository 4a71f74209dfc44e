# The tuning budget every method of the factorial gets (`tune`, docs/results.md, "The tuning
# sweep"): its frozen cell's head, input and switches, then 4 values of its adaptation scale
# (the inner step size; TecNets' hinge margin, as it has no inner step; contextual's trunk
# width, as it has neither)
# x 2 outer learning rates, each a short run of configs/factorial.yaml cut to 500 iterations
# (a third of a cell's), seed 0, scored with its own demo and another task's on the
# validation split (MIL: robot demos, test3_val). Each method's choice
# (learned.reporting.tuning.choose) is the best own-demo score among its cells whose gap to the
# swapped-demo score is at least 15 points, else its largest gap. Nothing here reads a test split.
#
#   tune --grid configs/tuning.yaml --runs runs/tuning --train data64/paper_train.h5 \
#       --val data64/paper_val.h5 --val-robot data64/paper_test3_val.h5 --record results/tuning_64px.jsonl
train_config: factorial.yaml   # relative to this file
iterations: 500
seed: 0
outer_lr: [1.0e-3, 3.0e-3]
methods:
  daml:
    options: [head=CL, hue_bins=16, demo_recognition=true]
    axis: inner_lr
    values: [5.0e-4, 5.0e-3, 5.0e-2, 0.5]
  mlma-daml:
    options: [fcl_temperature=10.0, fcl_matching_init=true]
    axis: inner_lr
    values: [5.0, 20.0, 50.0, 200.0]
  mil:
    options: [head=CL, bias_transformation=10, demo_recognition=true]
    axis: inner_lr
    values: [5.0e-4, 5.0e-3, 5.0e-2, 0.5]
    robot_demos: true
  tecnets:
    options: []
    axis: margin
    values: [0.01, 0.1, 0.3, 1.0]
  contextual:                     # no inner step and no hinge loss: the trunk's width
    options: []
    axis: channels
    values: [16, 32, 48, 64]
  tar-mil:
    options: [head=CL]
    axis: inner_lr
    values: [5.0e-4, 5.0e-3, 5.0e-2, 0.5]
  mlma-daml++:
    options: []
    axis: inner_lr
    values: [5.0, 20.0, 50.0, 200.0]
  mlma-daml++-faithful:
    options: []
    axis: inner_lr
    values: [1.0e-4, 1.0e-3, 1.0e-2, 0.1]
