# ARNA disinfection task, thesis Ch. 5 (average operator over 15 users): the expected time to *finish*.
#
# Sources
#   - Module probabilities and times: Table 5.1 (autonomous and manual, averaged over all samples).
#     "Prob." is read as the probability that the module FAILS (an error rate): with failures that
#     go back and run modules again, the other reading (success) makes the average operator's
#     expected time to finish over 7 hours, and it would make Table 5.3's "low-performing" user
#     more reliable than the average at every manual module; as error rates, that user fails more
#     often at every one of them (e.g. object tracking 0.57 vs 0.16), as the prose says. Each `p`
#     below is 1 - Prob.; "Time" is the module's cost mu in seconds.
#   - Structure: the prose of section 5.2 and Fig. 5.1 (the figure itself is missing):
#       * target identification (P1) is needed only before autonomous alignment (P2): the `align`
#         node's autonomous mode is a zero-cost dispatch into `target_id`, followed by the autonomous
#         alignment module at `align_auto` (so P2 labels two nodes, as Fig. 6.2 allows);
#       * manual kinematic bounds (P4) may skip tracking-mode selection (P5) and go straight to
#         placement (P6); after autonomous P4, P5 is required.
#   - Failure models, section 5.2's list, as transitions (`failure_to`):
#       * Model III (P1, P2: "rectifiable with intervention"; P7: "all failures must transition to
#         earlier states"): P1 and P2 go back to the state before the failed module and run it again;
#         a failed coverage (P7) goes back to placement (P6), on which it is contingent;
#       * Model I (P3, P5: "failure results in a process reset"): back to the start S;
#       * Model II (P4, P6, "mixed"): an autonomous failure resets (back to S), a manual failure
#         "need only fail back to target alignment" (back to `align`).
# Assumptions (the thesis gives no numbers for these)
#   - A reset costs RESET = 60 s (bringing the robot back to the start pose), paid as the failure cost
#     before the process starts again; going back to an earlier state (Model III, a manual Model II
#     failure) costs nothing itself: the modules run again and their times are charged again.
#   - The start state S is a fixed step of zero cost.
# With these loops E(start) is the expected time to finish the task, restarts included; the thesis'
# published level costs (Table 5.2) are not reproducible from Table 5.1; see the README, section
# "Thesis vs vaplan", for each published number, ours, and why they differ.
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
    manual: {cost: 35, next: [{to: track, p: 0.68}], failure_to: align}
    autonomous: {cost: 0, next: [{to: target_id, p: 1}]}
  target_id:
    subtask: P1
    autonomous: {cost: 24, next: [{to: align_auto, p: 0.10}], failure_to: target_id}
    manual: {cost: 36, next: [{to: align_auto, p: 0.63}], failure_to: target_id}
  align_auto:
    subtask: P2
    autonomous: {cost: 17, next: [{to: track, p: 0.50}], failure_to: align_auto}
  track:
    subtask: P3
    autonomous: {cost: 13, next: [{to: kinematics, p: 0.59}], failure_cost: 60, failure_to: S}
    manual: {cost: 49, next: [{to: kinematics, p: 0.84}], failure_cost: 60, failure_to: S}
  kinematics:
    subtask: P4
    autonomous:
      cost: 15
      groups:
        - {next: [{to: tracking_mode, p: 0.33}], failure_cost: 60, failure_to: S}
    manual:
      cost: 47
      groups:
        - {next: [{to: placement, p: 0.77}], failure_to: align}
        - {next: [{to: tracking_mode, p: 0.77}], failure_to: align}
  tracking_mode:
    subtask: P5
    autonomous: {cost: 24, next: [{to: placement, p: 0.64}], failure_cost: 60, failure_to: S}
    manual: {cost: 13, next: [{to: placement, p: 0.85}], failure_cost: 60, failure_to: S}
  placement:
    subtask: P6
    autonomous:
      cost: 11
      groups:
        - {next: [{to: coverage, p: 0.84}], failure_cost: 60, failure_to: S}
    manual:
      cost: 15
      groups:
        - {next: [{to: coverage, p: 0.73}], failure_to: align}
  coverage:
    subtask: P7
    autonomous: {cost: 21, next: [{to: G, p: 0.87}], failure_to: placement}
    manual: {cost: 13, next: [{to: G, p: 0.85}], failure_to: placement}
  G: {goal: true}
