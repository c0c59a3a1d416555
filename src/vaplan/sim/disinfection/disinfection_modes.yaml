# The simulated disinfection cell's task graph with several modes and scenes: the graph of
# disinfection_skeleton.yaml (its structure, failure models and placeholders are described there)
# with three modules beyond the thesis' two:
#   - P1 `autonomous_cascade` (degree 1, beside `autonomous`, the depth-proud-region detector): the
#     thesis' P1 method, the boosted Haar cascade on the colour image (door_haar.py);
#   - P6 `assisted` (degree 0.5): the person marks the coverage start on the image, the system
#     moves the coverage plan to start there and the robot servos the nozzle to it
#     (door_assisted.py); its failures fall back to kinematic bounding, as the manual P6's do;
# and the scene as a context: `clear` and `glare` (the handle's finish washed out in every frame,
# a share of its pixels without depth), told apart by the scene classifier (door_scene.py).
# `changes` are empty here: the placeholders are the same in both scenes; `vaplan experiment
# disinfection --contexts` fits each scene from its own trials and writes the fitted file.
format: vaplan/1
name: Disinfection cell (simulated ARNA, door handle), several modes and scenes
units: s
modes: {manual: 0, assisted: 0.5, autonomous: 1, autonomous_cascade: 1}
contexts:
  clear: {p: 0.7}
  glare: {p: 0.3}
start: S
subtasks:
  P1: Target identification
  P2: Alignment of robot to target
  P3: Corrections to object tracking
  P4: Assignment of kinematic bounds
  P5: Measurement and tracking mode selection
  P6: Placement of end-effector
  P7: Tracking of coverage trajectory
nodes:
  S:
    fixed: {cost: 0, next: [{to: align, p: 1}]}
  align:
    subtask: P2
    manual: {cost: 1, next: [{to: track, p: 0.5}], failure_to: track}
    autonomous: {cost: 0, next: [{to: target_id, p: 1}]}
  target_id:
    subtask: P1
    autonomous: {cost: 1, next: [{to: align_auto, p: 0.5}], failure_to: track}
    manual: {cost: 1, next: [{to: align_auto, p: 0.5}], failure_to: track}
    autonomous_cascade: {cost: 1, next: [{to: align_auto, p: 0.5}], failure_to: track}
  align_auto:
    subtask: P2
    autonomous: {cost: 1, next: [{to: track, p: 0.5}], failure_to: track}
  track:
    subtask: P3
    autonomous: {cost: 1, next: [{to: kinematics, p: 0.5}], failure_to: S}
    manual: {cost: 1, next: [{to: kinematics, p: 0.5}], failure_to: S}
  kinematics:
    subtask: P4
    autonomous: {cost: 1, next: [{to: tracking_mode, p: 0.5}], failure_to: S}
    manual: {cost: 1, next: [{to: tracking_mode_mb, p: 0.3}, {to: placement_mb, p: 0.2}], failure_to: align}
  tracking_mode:
    subtask: P5
    autonomous: {cost: 1, next: [{to: placement, p: 0.5}], failure_to: S}
    manual: {cost: 1, next: [{to: placement, p: 0.5}], failure_to: S}
  placement:
    subtask: P6
    autonomous: {cost: 1, next: [{to: coverage, p: 0.5}], failure_to: S}
    manual: {cost: 1, next: [{to: coverage, p: 0.5}], failure_to: kinematics}
    assisted: {cost: 1, next: [{to: coverage, p: 0.5}], failure_to: kinematics}
  coverage:
    subtask: P7
    autonomous: {cost: 1, next: [{to: G, p: 0.5}], failure_to: placement}
    manual: {cost: 1, next: [{to: G, p: 0.5}], failure_to: placement}
  tracking_mode_mb:
    subtask: P5
    autonomous: {cost: 1, next: [{to: placement_mb, p: 0.5}], failure_to: S}
    manual: {cost: 1, next: [{to: placement_mb, p: 0.5}], failure_to: S}
  placement_mb:
    subtask: P6
    autonomous: {cost: 1, next: [{to: coverage_mb, p: 0.5}], failure_to: S}
    manual: {cost: 1, next: [{to: coverage_mb, p: 0.5}], failure_to: kinematics}
    assisted: {cost: 1, next: [{to: coverage_mb, p: 0.5}], failure_to: kinematics}
  coverage_mb:
    subtask: P7
    autonomous: {cost: 1, next: [{to: G, p: 0.5}], failure_to: placement_mb}
    manual: {cost: 1, next: [{to: G, p: 0.5}], failure_to: placement_mb}
  G: {goal: true}
