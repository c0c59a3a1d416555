# The simulated disinfection cell's task graph (thesis Ch. 5, section 5.2; Fig. 5.1 is missing).
#
# Structure, from the prose of section 5.2:
#   - target identification (P1) is needed only before autonomous alignment (P2): the `align`
#     node's autonomous mode is a zero-cost dispatch into `target_id`, then the autonomous
#     alignment module at `align_auto`;
#   - a manual kinematic bounding (P4) may go straight to placement (P6) when the operator names
#     the coverage model while bounding; after an autonomous P4, tracking-mode selection (P5) is
#     required;
#   - P5, P6 and P7 compute from P4's bounds, and whether a person or the robot drew them changes
#     how they fare (a hidden modality, section 5.2: the node is split): `tracking_mode`,
#     `placement` and `coverage` follow an autonomous P4, `tracking_mode_mb`, `placement_mb` and
#     `coverage_mb` a manual one (P7 too, so that its failure returns to the placement of the same
#     bounds).
# Failure models (section 5.2), as transitions of the cell (`failure_to`):
#   - P1, P2: Model III, rectifiable later: a failure continues at object tracking (P3);
#   - P3, P5: Model I, a failure resets the process: back to the start (the cell drives back);
#   - P4: Model II, an autonomous failure resets, a manual one falls back to alignment;
#   - P6: Model II (mixed): an autonomous failure resets, a manual one falls back to bounding;
#   - P7: Model III, back to an earlier state: placement (P6) of the same bounds.
# Numbers: placeholders (1 s, p = 0.5; failure costs 0: the recovery itself is the next module's
# measured time, the reset the start node's); `vaplan experiment disinfection` measures and fits them.
format: vaplan/1
name: Disinfection cell (simulated ARNA, door handle)
units: s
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
  coverage_mb:
    subtask: P7
    autonomous: {cost: 1, next: [{to: G, p: 0.5}], failure_to: placement_mb}
    manual: {cost: 1, next: [{to: G, p: 0.5}], failure_to: placement_mb}
  G: {goal: true}
