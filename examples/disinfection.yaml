# ARNA disinfection task, thesis Ch. 5 (average operator over 15 users).
#
# Sources
#   - Module probabilities and times: Table 5.1 (autonomous and manual, averaged over all samples).
#     "Prob." is read as the probability that the module succeeds; "Time" as its cost mu in seconds.
#   - Structure: the prose of section 5.2 and Fig. 5.1 (the figure itself is missing):
#       * target identification (P1) is needed only before autonomous alignment (P2): the `align`
#         node's autonomous mode is a zero-cost dispatch into `target_id`, followed by the autonomous
#         alignment module at `align_auto` (so P2 labels two nodes, as Fig. 6.2 allows);
#       * manual kinematic bounds (P4) may skip tracking-mode selection (P5) and go straight to
#         placement (P6); after autonomous P4, P5 is required;
#       * failure models per subtask: P1, P2, P7 Model III (rectifiable: one group with a failure
#         cost); P3, P5 Model I (failure resets the process); P4, P6 Model II (groups).
# Assumptions (the thesis gives no numbers for these)
#   - A rectifiable failure (Model III) costs the corrective step: the operator redoing the module
#     manually (the manual module's time).
#   - A reset (Models I/II, autonomous P4) costs RESET = 60 s, the time to bring the robot back to the
#     start pose; a manual P4 failure only falls back to alignment: the manual alignment time, 35 s.
#   - The start state S is a fixed step of zero cost.
# The thesis' published level costs (Table 5.2) are not reproducible from Table 5.1; see
# the README, section "Thesis vs vaplan", for each published number, ours, and why they differ.
format: vaplan/1
name: ARNA disinfection (average operator)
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
    manual: {cost: 35, next: [{to: track, p: 0.32}], failure_cost: 35}
    autonomous: {cost: 0, next: [{to: target_id, p: 1}]}
  target_id:
    subtask: P1
    autonomous: {cost: 24, next: [{to: align_auto, p: 0.90}], failure_cost: 36}
    manual: {cost: 36, next: [{to: align_auto, p: 0.37}], failure_cost: 36}
  align_auto:
    subtask: P2
    autonomous: {cost: 17, next: [{to: track, p: 0.50}], failure_cost: 35}
  track:
    subtask: P3
    autonomous: {cost: 13, next: [{to: kinematics, p: 0.41}], failure_cost: 60}
    manual: {cost: 49, next: [{to: kinematics, p: 0.16}], failure_cost: 60}
  kinematics:
    subtask: P4
    autonomous:
      cost: 15
      groups:
        - {next: [{to: tracking_mode, p: 0.67}], failure_cost: 60}
    manual:
      cost: 47
      groups:
        - {next: [{to: placement, p: 0.23}], failure_cost: 35}
        - {next: [{to: tracking_mode, p: 0.23}], failure_cost: 35}
  tracking_mode:
    subtask: P5
    autonomous: {cost: 24, next: [{to: placement, p: 0.36}], failure_cost: 60}
    manual: {cost: 13, next: [{to: placement, p: 0.15}], failure_cost: 60}
  placement:
    subtask: P6
    autonomous:
      cost: 11
      groups:
        - {next: [{to: coverage, p: 0.16}], failure_cost: 60}
    manual:
      cost: 15
      groups:
        - {next: [{to: coverage, p: 0.27}], failure_cost: 60}
  coverage:
    subtask: P7
    autonomous: {cost: 21, next: [{to: G, p: 0.13}], failure_cost: 13}
    manual: {cost: 13, next: [{to: G, p: 0.15}], failure_cost: 13}
  G: {goal: true}
